"""Pins: values that must not change without a reason written in the commit.

- the wire transcript of one seeded CONClave round (a digest over every frame);
- a small pinned campaign (one quick-protocol run, E2, E6, E10, E14, CONClave and TruPercept):
  every column of every test's row except the wall time;
- ``conclave report docs/results/paper`` rebuilds the summary.json stored beside results.csv.

After an intended change, regenerate the first two with
``PYTHONPATH=. python tests/regression/regen_pins.py`` and say why in the commit message.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.regression import pins

ROOT = Path(__file__).resolve().parents[2]


def test_transcript_digest_of_one_seeded_round(small_bank):
    assert pins.transcript_digest(small_bank) == pins.load()["transcript"]


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        try:
            x, y = float(a), float(b)
        except (TypeError, ValueError):
            return False
        if math.isnan(x) or math.isnan(y):
            return math.isnan(x) and math.isnan(y)
        return x == y or math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


@pytest.mark.slow
@pytest.mark.parametrize("one_unit", [False, True], ids=["unit-per-defense", "one-unit"])
def test_pinned_campaign(small_bank, one_unit):
    got = pins.pinned_campaign(small_bank, one_unit)
    want = pins.load()["campaign"]
    assert [r["test_id"] for r in got] == [r["test_id"] for r in want]
    diffs = [
        (g["test_id"], k, w[k], g.get(k))
        for g, w in zip(got, want, strict=True)
        for k in w
        if not _same(g.get(k), w[k])
    ]
    assert not diffs, f"pinned results changed (test, column, pinned, now): {diffs}"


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
