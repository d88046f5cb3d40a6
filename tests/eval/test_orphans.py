"""A campaign or a policy search killed with SIGKILL leaves no process behind (workers,
resource tracker).

Workers watch their parent (conclave_env/workers.py) from the moment their initializer runs; the
test kills the campaign once its workers have written a first result; the same for the policy
search's workers (training/search.py).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _children(pid: int) -> set[int]:
    """Live (non-zombie) processes whose parent is ``pid``, read from /proc."""
    out = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if fields[0] != "Z" and int(fields[1]) == pid:
            out.add(int(entry))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


def _kill_once_written(cmd: list[str], written, min_kids: int = 3) -> None:
    """Run ``cmd``; once ``written()`` holds (its pool is working), SIGKILL it; then every
    process it had started must be gone within 5 s."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 300
        kids: set[int] = set()
        while time.time() < deadline and proc.poll() is None:
            kids |= _children(proc.pid)
            if written():
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the run ended before it could be killed"
        kids |= _children(proc.pid)
        assert len(kids) >= min_kids, f"expected workers and a resource tracker, saw {kids}"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    killed = time.time()
    while time.time() < killed + 5.0 and any(_alive(k) for k in kids):
        time.sleep(0.1)
    survivors = [k for k in kids if _alive(k)]
    for k in survivors:  # do not leave them running even when the test fails
        os.kill(k, signal.SIGKILL)
    assert not survivors, f"{len(survivors)} of {len(kids)} processes outlived the run by 5 s"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_sigkilled_campaign_leaves_no_workers(small_bank, tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "conclave_cli",
        "eval",
        "--faults",
        "E1,E6",
        "--defenses",
        "conclave",
        "--runs",
        "2",
        "--workers",
        "2",
        "--bank",
        str(small_bank),
        "--out",
        str(tmp_path / "c"),
    ]
    results = tmp_path / "c" / "results.csv"
    # kill while the pool works: its workers (and the resource tracker) are running and the
    # first test has been written
    _kill_once_written(cmd, lambda: results.exists() and len(results.read_text().splitlines()) >= 2)


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_sigkilled_policy_search_leaves_no_workers(small_bank, tmp_path):
    out = tmp_path / "cem"
    cmd = [sys.executable, "-m", "conclave_cli", "train", "--algorithm", "CEM"]
    cmd += ["--defense", "none", "--envs", "2", "--iterations", "50", "--population", "4"]
    cmd += ["--search-episodes", "1", "--max-rounds", "20", "--bank", str(small_bank)]
    cmd += ["--no-progress", "--no-tensorboard", "--out", str(out)]
    # the first iteration's record is written once the workers have played its candidates
    _kill_once_written(cmd, lambda: (out / "training.json").exists())
