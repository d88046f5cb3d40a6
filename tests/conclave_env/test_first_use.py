"""First use on an empty cache: the scene bank records from any kind of caller.

Each test runs a fresh Python in a subprocess with ``CONCLAVE_CACHE`` pointing at an empty
folder, as a new user's first script, notebook cell or ``python -c`` line would, none of them
guarded by ``if __name__ == "__main__":``. Recording uses two worker processes, so a worker that
re-imported the caller's ``__main__`` would re-run it and break the pool.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: a first use with a small bank (2 scenes of 12 s): what a user's script does, unguarded
SMALL = """
import numpy as np
import conclave_env
from conclave_env.scene.bank import BankSpec, SceneBank

bank = SceneBank.default(BankSpec(scenes=2, duration_s=12.0))
env = conclave_env.parallel_env(defense="conclave", bank=bank, max_rounds=5)
observations, infos = env.reset(seed=0)
env.step({a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents})
print("FIRST-USE-OK", sorted(p.name for p in bank.folder.iterdir()))
"""

#: the default bank, exactly the README's first call
DEFAULT = """
import conclave_env
env = conclave_env.parallel_env(defense="conclave")
env.reset(seed=0)
print("FIRST-USE-OK")
"""


def run_python(argv: list[str], cache: Path, stdin: str | None = None, timeout: float = 300):
    """A fresh interpreter (the repository importable, the cache empty) running ``argv``."""
    env = dict(os.environ, CONCLAVE_CACHE=str(cache), PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, *argv],
        input=stdin,
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        cwd=cache.parent,
    )


def check_first_use(done: subprocess.CompletedProcess, cache: Path, scenes: int = 2) -> None:
    assert done.returncode == 0, done.stderr[-3000:]
    assert "FIRST-USE-OK" in done.stdout
    # it said what it was doing (and how long it would take) before the progress bar
    line = next(x for x in done.stderr.splitlines() if x.startswith("conclave-env: recording"))
    assert f"recording {scenes} scene(s)" in line and "about" in line and str(cache) in line
    assert done.stderr.index("conclave-env: recording") < done.stderr.index("recording scene bank")
    (folder,) = cache.iterdir()
    assert (folder / "bank.json").exists()
    assert sorted(p.name for p in folder.glob("scene_*.npz")) == [
        f"scene_{k}.npz" for k in range(scenes)
    ]


@pytest.mark.slow
def test_an_unguarded_script_records_the_bank_on_first_use(tmp_path):
    script = tmp_path / "first.py"
    script.write_text(SMALL)
    cache = tmp_path / "cache"
    check_first_use(run_python([str(script)], cache), cache)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["python -c", "notebook cell"])
def test_a_command_line_or_a_notebook_cell_records_the_bank_on_first_use(tmp_path, how):
    cache = tmp_path / "cache"
    if how == "python -c":
        done = run_python(["-c", SMALL], cache)
    else:  # a kernel runs cells with exec in its own __main__, which has no file
        cell = f"exec(compile({SMALL!r}, '<cell 1>', 'exec'), globals())"
        done = run_python(["-"], cache, stdin=cell)
    check_first_use(done, cache)


@pytest.mark.slow
def test_the_default_bank_records_from_an_unguarded_script(tmp_path):
    """The README's first call on an empty cache (the 4-scene default bank: about a minute)."""
    script = tmp_path / "first.py"
    script.write_text(DEFAULT)
    cache = tmp_path / "cache"
    check_first_use(run_python([str(script)], cache, timeout=900), cache, scenes=4)


def _unregistered_live(spec):
    """A map's live scene whose module registers nothing when a worker imports it."""
    raise AssertionError("only the workers record this map, and they do not know it")


@pytest.mark.slow
def test_a_failed_recording_worker_is_reported_and_leaves_the_bank_incomplete(
    tmp_path, monkeypatch
):
    """A worker that fails raises SceneError with the worker's own message; no bank.json."""
    from conclave_env.errors import SceneError
    from conclave_env.scene import bank
    from conclave_env.scene.highway import INTERSECTION

    monkeypatch.setattr(bank, "MAPS", dict(bank.MAPS))
    bank.register_map("unknown-to-workers", INTERSECTION, _unregistered_live)
    spec = bank.BankSpec(scenes=2, duration_s=12.0, scene="unknown-to-workers")
    with pytest.raises(SceneError, match="cannot record map 'unknown-to-workers'"):
        bank.record_bank(spec, tmp_path / "bank", show_progress=False, workers=2)
    assert not (tmp_path / "bank" / "bank.json").exists()
