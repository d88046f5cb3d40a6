"""Pins: values that must not change without a reason written in the commit.

- the wire transcript of one seeded CONClave round: its layout (frames, types, sizes, headers)
  and the round's verdicts, stored; its bytes, compared between two plays in one run;
- a small pinned campaign (one quick-protocol run, E2, E6, E10, E14, CONClave and TruPercept):
  every column of every test's row except the wall time, verdicts and counts exactly, floats to
  a relative tolerance;
- ``conclave report docs/results/paper`` rebuilds the summary.json stored beside results.csv.

Every stored value is the same on every x86-64 or arm64 CPU (tests/regression/pins.py says
why). After an intended change, regenerate the first two with
``PYTHONPATH=. python tests/regression/regen_pins.py`` and say why in the commit message.
"""

from __future__ import annotations

import copy
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.regression import pins

ROOT = Path(__file__).resolve().parents[2]


def test_transcript_layout_of_one_seeded_round(small_bank):
    """Frame count, bytes, frames and bytes per message type, every frame's header and the
    round's verdicts: fixed-width fields and counts, so no float's last bit changes them."""
    assert pins.transcript_layout(small_bank) == pins.load()["transcript"]


def test_transcript_bytes_are_the_same_in_two_plays(small_bank):
    """The bytes carry floats, so they are compared within one run: a second seeded play of the
    round puts the same bytes on the wire, and another seed does not."""
    first = pins.transcript_digest(small_bank)
    assert pins.transcript_digest(small_bank) == first
    seed = pins.TRANSCRIPT_SEED
    try:
        pins.TRANSCRIPT_SEED = seed + 1
        assert pins.transcript_digest(small_bank) != first
    finally:
        pins.TRANSCRIPT_SEED = seed


def test_campaign_comparison_sees_each_column():
    """A changed verdict, count or text, or a float beyond the tolerance, is a mismatch; a
    float within it, or a float list within it, is not."""
    want = pins.load()["campaign"]
    assert pins.campaign_mismatches(copy.deepcopy(want), want) == []
    row = next(r for r in want if r["detected"] == 1)
    i = want.index(row)
    for key, value in (
        ("detected", 0),
        ("detected_by", "protocol" if row["detected_by"] != "protocol" else "trust"),
        ("false_alarms", row["false_alarms"] + 1),
        ("rmse_m", row["rmse_m"] * (1 + 10 * pins.CAMPAIGN_RTOL)),
        ("honest_peaks", row["honest_peaks"] + " 1.0"),
        ("ttd_s", ""),
    ):
        got = copy.deepcopy(want)
        got[i][key] = value
        assert pins.campaign_mismatches(got, want), key
    got = copy.deepcopy(want)
    got[i]["rmse_m"] *= 1 + 1e-12
    got[i]["honest_peaks"] = " ".join(
        repr(float(x) * (1 - 1e-12)) for x in row["honest_peaks"].split()
    )
    assert pins.campaign_mismatches(got, want) == []


@pytest.mark.slow
@pytest.mark.parametrize("one_unit", [False, True], ids=["unit-per-defense", "one-unit"])
def test_pinned_campaign(small_bank, one_unit):
    """Every cell of the pinned campaign: verdicts, counts and text exactly, floats to
    pins.CAMPAIGN_RTOL (far above the noise of numpy's and OpenBLAS's per-CPU kernels)."""
    got = pins.pinned_campaign(small_bank, one_unit)
    diffs = pins.campaign_mismatches(got, pins.load()["campaign"])
    assert not diffs, f"pinned results changed (test, column, pinned, now): {diffs}"


@pytest.mark.slow
def test_report_rebuilds_the_paper_summary(tmp_path):
    """The stored paper report is what `conclave report` makes of its own results.csv."""
    folder = tmp_path / "paper"
    shutil.copytree(ROOT / "docs" / "results" / "paper", folder)
    stored = json.loads((folder / "summary.json").read_text())
    (folder / "summary.json").unlink()
    (folder / "report.md").unlink()
    done = subprocess.run(
        [sys.executable, "-m", "conclave_cli", "report", str(folder)],
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"},
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads((folder / "summary.json").read_text()) == stored
    assert (folder / "report.md").read_text() == (ROOT / "docs/results/paper/report.md").read_text()
