"""docs/extending.md's "Add a scene" worked example, done exactly as the page says."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from tests.helpers import honest_actions

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "extending.md"
EXAMPLE = ROOT / "examples" / "crossing_scene.py"


def blocks() -> list[str]:
    """The python blocks of the page's "Add a scene" section, in order."""
    section = PAGE.read_text().split("## Add a scene\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_the_page_shows_the_example_file_unchanged():
    assert blocks()[0] == EXAMPLE.read_text()


def test_the_crossing_scene_as_the_page_uses_it(monkeypatch):
    monkeypatch.chdir(ROOT)  # the page's snippet runs from the repository root
    monkeypatch.syspath_prepend(str(ROOT))
    namespace: dict = {}
    exec(compile(blocks()[1], str(PAGE), "exec"), namespace)  # noqa: S102 - the page's own code
    env = namespace["env"]
    center = np.array([50.0, 0.0])
    assert np.array_equal(env.unwrapped.scene.geometry.center_xy, center)
    env.step(honest_actions(env))
    record = env.unwrapped.last_round
    sent, sensed = record.sent["cav_1"].tracks, record.sensing.reports["cav_1"].tracks
    assert len(sent) == len(sensed) + 1  # E6 inserted one ghost ...
    ghost = [p for p in sent.position if not (sensed.position == p).all(axis=1).any()]
    assert np.hypot(*(ghost[0] - center)) <= 15.0  # ... inside the scene's junction
    cis = record.sensing.true_pose[4:, :2]
    assert np.allclose(cis, center + np.array([[14.0, 14.0], [-14.0, -14.0]]))
    import conclave_env

    parallel_api_test(conclave_env.parallel_env(scene="crossing", max_rounds=30), num_cycles=40)


@pytest.mark.slow
def test_the_crossing_scene_records_into_a_bank_and_replays_exactly(tmp_path, monkeypatch):
    """register_map: a custom scene's traffic recorded by parallel workers (which import the
    map's module) replays exactly what the live scene computes, with its geometry."""
    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    import crossing_scene  # noqa: F401 - registers scene="crossing" and its map

    import conclave_env
    from conclave_env.scene.bank import BankSpec, record_bank

    spec = BankSpec(scenes=2, duration_s=12.0, scene="crossing")
    folder = record_bank(spec, tmp_path / "bank", show_progress=False, workers=2)
    live = conclave_env.parallel_env(scene="crossing", max_rounds=8)
    replay = conclave_env.parallel_env(bank=folder, max_rounds=8)
    assert np.array_equal(replay.unwrapped.scene.geometry.center_xy, [50.0, 0.0])
    for env in (live, replay):
        env.reset(seed=0, options={"scene_index": 1})
    for _ in range(8):
        zeros = honest_actions(live)
        a, *_ = live.step(zeros)
        b, *_ = replay.step(zeros)
        for agent in a:
            assert np.array_equal(a[agent], b[agent])
