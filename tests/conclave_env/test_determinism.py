"""Same seed, same episode; another seed, another episode; bank replay equals live."""

from __future__ import annotations

import numpy as np
import pytest

import conclave_env
from conclave_env.scene.bank import BankScene, SceneBank
from conclave_env.scene.highway import LiveScene
from tests.conftest import SMALL_BANK


def run(env, seed, rounds, options=None):
    obs, infos = env.reset(seed=seed, options=options)
    trace = [(obs, infos)]
    for _ in range(rounds):
        obs, rewards, _, _, infos = env.step({a: np.zeros(10) for a in env.agents})
        trace.append((obs, infos, rewards))
    return trace


def same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float):
        return a == b or (a != a and b != b)
    return a == b


def test_same_seed_same_100_rounds(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=100)
    a = run(env, 7, 100)
    b = run(conclave_env.parallel_env(bank=small_bank, max_rounds=100), 7, 100)
    assert same(a, b)


def test_other_seed_differs(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=20)
    a = run(env, 1, 20)
    b = run(env, 2, 20)
    assert not same(a, b)


@pytest.mark.slow
def test_bank_scene_equals_live_recording(small_bank):
    bank = BankScene(SceneBank(small_bank))
    live = LiveScene(SMALL_BANK.n_cavs, SMALL_BANK.frame_hz, max_vehicles=SMALL_BANK.max_vehicles)
    assert bank.reset(1).equals(live.reset(SMALL_BANK.scene_seed(1)))
    for _ in range(120):
        assert bank.advance(5).equals(live.advance(5))


def test_env_bank_equals_env_live(small_bank):
    bank_env = conclave_env.parallel_env(scene="bank", bank=small_bank, max_rounds=15)
    live_env = conclave_env.parallel_env(scene="live", max_rounds=15)
    a = run(bank_env, 3, 15, {"scene_index": 0})
    b = run(live_env, 3, 15, {"scene_index": 0})
    assert same(a, b)


def test_same_seed_same_episode_again_in_the_same_env_with_a_stateful_fault(small_bank):
    """A fault may keep per-episode state (E14 draws its direction at its first round): a second
    episode on the same seed in the same environment repeats the first, the pose shift too."""
    import attacks

    env = conclave_env.parallel_env(
        bank=small_bank,
        max_rounds=6,
        info_level="full",
        faults=[attacks.make("E14", "cav_1", 5.0, 2.0, n="metres")],
    )
    shifts = []
    traces = []
    for _ in range(2):
        traces.append(run(env, 0, 6))
        rec = env.unwrapped.last_round
        shifts.append(rec.sent["cav_1"].pose[:2] - rec.sensing.reports["cav_1"].pose[:2])
    assert np.hypot(*shifts[0]) > 4.9  # the fault acted
    np.testing.assert_array_equal(shifts[0], shifts[1])
    assert same(traces[0], traces[1])
