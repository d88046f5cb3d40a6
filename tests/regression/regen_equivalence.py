"""Regenerate tests/regression/equivalence.json after an intended change of behaviour.

    PYTHONPATH=. python tests/regression/regen_equivalence.py [BANK]

Records the test bank (the one tests/conftest.py uses) into a temporary folder, or uses BANK if it
holds that bank already, and rewrites the digests. Speed work must not need this: a fast path
that changes a digest is not bitwise identical to the reference path.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.regression import equivalence, pins  # noqa: E402


def main() -> None:
    with pins.regen_bank(sys.argv) as bank:
        digests = equivalence.all_digests(bank)
    equivalence.EQUIVALENCE.write_text(json.dumps(digests, indent=1, sort_keys=True) + "\n")
    print(f"wrote {equivalence.EQUIVALENCE}: {len(digests)} digests")


if __name__ == "__main__":
    main()
