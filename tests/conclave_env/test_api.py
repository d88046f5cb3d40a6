"""PettingZoo's own API tests and Gymnasium's checker on every form of the environment."""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test

import conclave_env
from tests.helpers import honest_actions


def test_parallel_api(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=30)
    parallel_api_test(env, num_cycles=40)


def test_aec_api(small_bank):
    env = conclave_env.env(bank=small_bank, max_rounds=30)
    api_test(env, num_cycles=40)


def test_agent_names_and_contract_infos(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=5, info_level="full")
    obs, infos = env.reset(seed=0)
    assert env.possible_agents == ["cav_0", "cav_1", "cav_2", "cav_3", "cis_0", "cis_1"]
    actions = honest_actions(env)
    obs, rewards, terms, truncs, infos = env.step(actions)
    for agent in env.possible_agents:
        info = infos[agent]
        assert {"trust", "flagged", "status", "reason", "time", "truth"} <= set(info)
        assert info["status"] in ("trusted", "distrusted", "rejected")
        assert info["time"] == 1.0
        assert obs[agent] in env.observation_space(agent)
        fused = info["fused"]
        assert fused["position"].shape[1:] == (2,) and fused["covariance"].shape[1:] == (2, 2)


def test_ground_truth_never_reaches_observations(small_bank):
    """Two episodes that differ only in hidden truth (cav_1 is faulty, but its faults never
    activate) give identical observations; and what an agent observes of its own pose is its
    belief, not the true pose the infos carry."""
    import attacks

    late = 10_000.0  # after the episode: the faults never act
    faults = [
        attacks.make(f, "cav_1", s, late)
        for f, s in [("E2", 5), ("E6", 1), ("E7", 100), ("E10", 1), ("E14", 5)]
    ]
    honest = conclave_env.parallel_env(bank=small_bank, max_rounds=6, info_level="full")
    hidden = conclave_env.parallel_env(
        bank=small_bank, max_rounds=6, faults=faults, info_level="full"
    )
    obs_a, info_a = honest.reset(seed=3)
    obs_b, info_b = hidden.reset(seed=3)
    steps = 0
    while honest.agents:
        for agent in honest.possible_agents:
            np.testing.assert_array_equal(obs_a[agent], obs_b[agent])
        zeros = honest_actions(honest)
        obs_a, _, _, _, info_a = honest.step(zeros)
        obs_b, _, _, _, info_b = hidden.step(zeros)
        steps += 1
        # the truth differs, and the infos say so
        assert info_b["cav_1"]["truth"]["faulty"] and not info_a["cav_1"]["truth"]["faulty"]
        for agent in ("cav_0", "cav_1", "cav_2", "cav_3"):
            true_xy = np.float32(np.array(info_a[agent]["truth"]["true_pose"][:2]) / 100.0)
            assert not np.array_equal(obs_a[agent][0:2], true_xy)  # localization error shows
    for agent in honest.possible_agents:
        np.testing.assert_array_equal(obs_a[agent], obs_b[agent])
    assert steps == 6


def test_truncates_at_max_rounds(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=3)
    env.reset(seed=1)
    for _ in range(3):
        _, _, terms, truncs, infos = env.step({a: np.zeros(10) for a in env.agents})
        assert not any(terms.values())
    assert all(truncs.values()) and env.agents == []
    assert infos["cav_0"]["time"] == 3.0


def test_gymnasium_attacker_view(small_bank):
    env = gymnasium.make(
        "conclave_env:Attacker-v1", attacker="cav_1", bank=small_bank, max_rounds=20
    )
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float) and not terminated
    conclave_env.register_envs()  # idempotent
    env.close()


def test_render_rgb_array(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=5, render_mode="rgb_array")
    env.reset(seed=0)
    env.step({a: np.zeros(10) for a in env.agents})
    frame = env.render()
    assert frame.shape == (600, 880, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # something is drawn
    env.close()
