"""PettingZoo's own API tests and Gymnasium's checker on every form of the environment."""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test

import conclave_env


def test_parallel_api(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=30)
    parallel_api_test(env, num_cycles=40)


def test_aec_api(small_bank):
    env = conclave_env.env(bank=small_bank, max_rounds=30)
    api_test(env, num_cycles=40)


def test_agent_names_and_contract_infos(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=5)
    obs, infos = env.reset(seed=0)
    assert env.possible_agents == ["cav_0", "cav_1", "cav_2", "cav_3", "cis_0", "cis_1"]
    actions = {a: np.zeros(10, np.float32) for a in env.agents}
    obs, rewards, terms, truncs, infos = env.step(actions)
    for agent in env.possible_agents:
        info = infos[agent]
        assert {"trust", "flagged", "status", "reason", "time", "truth"} <= set(info)
        assert info["status"] in ("trusted", "distrusted", "rejected")
        assert info["time"] == 1.0
        assert obs[agent] in env.observation_space(agent)
        fused = info["fused"]
        assert fused["position"].shape[1:] == (2,) and fused["covariance"].shape[1:] == (2, 2)
        assert "truth" not in str(obs[agent].dtype)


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
        "conclave_env:Attacker-v0", attacker="cav_1", bank=small_bank, max_rounds=20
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
    assert frame.shape == (600, 600, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # something is drawn
    env.close()
