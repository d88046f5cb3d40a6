"""ColludingParallelEnv against PettingZoo's own checks: API, global state, render metadata."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, state_test
from pettingzoo.utils.conversions import parallel_to_aec

from conclave_env.env.attacker import AttackerEnv, ColludingParallelEnv
from conclave_env.errors import ConfigError, EpisodeError

ROUNDS = 6


def game(bank, **kw) -> ColludingParallelEnv:
    return ColludingParallelEnv(
        attackers="cav_1,cis_0", defense="conclave", bank=bank, max_rounds=ROUNDS, **kw
    )


def zeros(env) -> dict:
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


def test_pettingzoo_parallel_api_and_state_tests(small_bank):
    parallel_api_test(game(small_bank), num_cycles=ROUNDS + 2)
    state_test(parallel_to_aec(game(small_bank)), game(small_bank), num_cycles=ROUNDS + 2)


def test_state_is_the_whole_games_state(small_bank):
    env = game(small_bank, agent_index=True)
    assert env.state_space is env.game.state_space
    n = len(env.game.possible_agents)  # every participant, the honest ones too
    assert env.state_space.shape == (n * env.game.observation_space("cav_0").shape[0],)
    with pytest.raises(RuntimeError, match="reset"):
        env.state()
    obs, _ = env.reset(seed=0)
    for _ in range(2):
        state = env.state()
        assert state in env.state_space
        size = env.observation_space("cav_1").shape[0]
        # the attackers' own observations sit at their places in the game's agent order
        for a in env.agents:
            at = env.game.possible_agents.index(a) * size
            assert np.array_equal(state[at : at + size], obs[a])
        obs, *_ = env.step(zeros(env))


def test_render_metadata_lists_the_modes_it_accepts(small_bank):
    for cls in (ColludingParallelEnv, AttackerEnv):
        assert set(cls.metadata["render_modes"]) == {"human", "rgb_array"}
    env = game(small_bank, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8


def test_unknown_agents_are_refused_with_config_errors(small_bank):
    env = game(small_bank)
    for method in (env.observation_space, env.action_space):
        with pytest.raises(ConfigError, match="cav_0") as err:
            method("cav_0")  # a participant, but not an attacker of this game
        assert err.value.field == "agent"
    env.reset(seed=0)
    actions = zeros(env) | {"cav_0": np.zeros(10, np.float32)}
    with pytest.raises(ConfigError, match="cav_0") as err:
        env.step(actions)  # would silently replace cav_0's own (honest) policy
    assert err.value.field == "actions"
    while env.agents:
        env.step(zeros(env))
    with pytest.raises(EpisodeError):
        env.step({})
