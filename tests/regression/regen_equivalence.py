"""Regenerate tests/regression/equivalence.json after an intended change of behaviour, or check it.

    PYTHONPATH=. python tests/regression/regen_equivalence.py [BANK]
    PYTHONPATH=. python tests/regression/regen_equivalence.py --check [BANK]

Records the test bank (the one tests/conftest.py uses) into a temporary folder, or uses BANK if it
holds that bank already, and rewrites the records (or, with ``--check``, compares them with the
stored ones and prints the largest float difference, relative to the sums of absolute values).
Speed work must not need to regenerate: a fast path that changes a record changes behaviour.

The pins hold on any CPU when ``--check`` passes under other numpy SIMD levels and OpenBLAS
kernels, each with its own freshly recorded bank (the bank is recorded by the CPU that runs the
tests), for example::

    NPY_DISABLE_CPU_FEATURES=X86_V3 python tests/regression/regen_equivalence.py --check
    OPENBLAS_CORETYPE=Prescott python tests/regression/regen_equivalence.py --check
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.regression import equivalence, pins  # noqa: E402


def main(argv: list[str]) -> int:
    check = "--check" in argv
    args = [a for a in argv if a != "--check"]
    with pins.regen_bank(args) as bank:
        records = equivalence.all_records(bank)
    if not check:
        equivalence.save(records)
        print(f"wrote {equivalence.EQUIVALENCE}: {len(records)} episodes")
        return 0
    want = equivalence.load()
    bad = {
        k: equivalence.mismatches(records[k], w, equivalence.rtol_of(k)) for k, w in want.items()
    }
    bad = {k: v for k, v in bad.items() if v}
    noise = sorted(((equivalence.noise(records[k], w), k) for k, w in want.items()), reverse=True)
    print("largest relative float differences (tolerance):")
    for value, key in noise[:8]:
        print(f"  {key}: {value:.3g} ({equivalence.rtol_of(key):g})")
    for key, lines in bad.items():
        print(key, *lines, sep="\n  ")
    print(f"{len(want) - len(bad)} of {len(want)} episodes match")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
