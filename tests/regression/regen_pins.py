"""Regenerate tests/regression/pins.json after an intended change of behaviour.

    PYTHONPATH=. python tests/regression/regen_pins.py [BANK]

Records the test bank (the one tests/conftest.py uses) into a temporary folder, or uses BANK if
it holds that bank already, recomputes the transcript digest and the pinned campaign, and
rewrites pins.json. Commit it with the reason the
pinned values changed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.regression import pins  # noqa: E402


def main() -> None:
    with pins.regen_bank(sys.argv) as bank:
        data = {
            "transcript": pins.transcript_digest(bank),
            "campaign": pins.pinned_campaign(bank),
        }
    pins.PINS.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {pins.PINS}")


if __name__ == "__main__":
    main()
