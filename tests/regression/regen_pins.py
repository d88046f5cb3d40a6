"""Regenerate tests/regression/pins.json after an intended change of behaviour, or check it.

    PYTHONPATH=. python tests/regression/regen_pins.py [BANK]
    PYTHONPATH=. python tests/regression/regen_pins.py --check [BANK]

Records the test bank (the one tests/conftest.py uses) into a temporary folder, or uses BANK if
it holds that bank already, recomputes the transcript layout and the pinned campaign, and
rewrites pins.json (or, with ``--check``, compares them with the stored ones and prints the
largest relative float difference). Commit a regenerated file with the reason the pinned values
changed. Check under other CPUs' kernels as regen_equivalence.py describes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.regression import pins  # noqa: E402


def main(argv: list[str]) -> int:
    check = "--check" in argv
    args = [a for a in argv if a != "--check"]
    with pins.regen_bank(args) as bank:
        data = {
            "transcript": pins.transcript_layout(bank),
            "campaign": pins.pinned_campaign(bank),
        }
        other = pins.pinned_campaign(bank, one_unit=True) if check else None
    if not check:
        pins.PINS.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        print(f"wrote {pins.PINS}")
        return 0
    want = pins.load()
    bad = data["transcript"] != want["transcript"]
    print("transcript layout:", "changed" if bad else "same")
    for name, got in (("unit-per-defense", data["campaign"]), ("one-unit", other)):
        diffs = pins.campaign_mismatches(got, want["campaign"])
        noise = pins.campaign_noise(got, want["campaign"])
        print(
            f"campaign {name}: {len(diffs)} cells changed, largest relative difference {noise:.3g}"
        )
        for d in diffs:
            print("  ", d)
        bad = bad or bool(diffs)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
