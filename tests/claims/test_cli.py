"""The command line (README.md, "Command line"): report, simulate and record, and exit codes:
0 on success, 2 with a one-line error (no traceback) on bad input."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def conclave(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, "-m", "conclave_cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )


def test_no_command_prints_help():
    done = conclave()
    assert done.returncode == 0 and "simulate" in done.stdout and "eval" in done.stdout


@pytest.mark.slow
def test_simulate(small_bank):
    done = conclave("simulate", "--rounds", "3", "--bank", str(small_bank))
    assert done.returncode == 0, done.stderr
    assert "3 rounds" in done.stdout and "fused picture: RMSE" in done.stdout
    for name in ("cav_0", "cav_3", "cis_1"):
        assert name in done.stdout
    bad = conclave("simulate", "--rounds", "0")
    assert bad.returncode == 2 and "--rounds" in bad.stderr
    missing = conclave("simulate", "--rounds", "2", "--bank", "/nonexistent/bank")
    assert missing.returncode == 2 and "error" in missing.stderr
    assert "Traceback" not in missing.stderr


@pytest.mark.slow
def test_record(tmp_path):
    out = tmp_path / "bank"
    done = conclave("record", "--scenes", "1", "--duration", "6", "--out", str(out))
    assert done.returncode == 0, done.stderr
    spec = json.loads((out / "bank.json").read_text())
    assert spec["scenes"] == 1 and spec["duration_s"] == 6.0
    assert (out / "scene_0.npz").stat().st_size > 0
    # the same folder with other parameters is refused, and left as it was
    again = conclave("record", "--scenes", "1", "--duration", "7", "--out", str(out))
    assert again.returncode == 2 and "other parameters" in again.stderr
    assert "Traceback" not in again.stderr
    assert json.loads((out / "bank.json").read_text()) == spec


@pytest.mark.slow
def test_report(tmp_path):
    folder = tmp_path / "paper"
    shutil.copytree(ROOT / "docs" / "results" / "paper", folder)
    for name in ("report.md", "summary.json", "ttd_per_fault.png"):
        (folder / name).unlink()
    done = conclave("report", str(folder))
    assert done.returncode == 0, done.stderr
    assert "sensor_extrinsics" in done.stdout and f"report: {folder}" in done.stdout
    for name in ("report.md", "summary.json", "ttd_per_fault.png"):
        assert (folder / name).stat().st_size > 0
    # rebuilt from results.csv alone: the committed figures (README's table) come back
    committed = json.loads((ROOT / "docs" / "results" / "paper" / "summary.json").read_text())
    rebuilt = json.loads((folder / "summary.json").read_text())
    assert rebuilt["defenses"] == committed["defenses"]
    missing = conclave("report", str(tmp_path / "nothing-here"))
    assert missing.returncode == 2 and "Traceback" not in missing.stderr
