"""The SuperSuit route tells SB3 a time limit from a termination, so SB3 bootstraps there.

SB3 adds ``gamma * V(terminal_observation)`` to the last reward of a slot whose info says
``TimeLimit.truncated``; SuperSuit's own SB3 wrapper folds truncations into ``dones`` and says
nothing, so every time limit would count as the end of the game.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")

from conclave_env.env.attacker import ColludingParallelEnv  # noqa: E402
from training.envs import supersuit_vec_env  # noqa: E402


class Countdown(ParallelEnv):
    """Two agents; the episode ends after ``rounds`` steps, terminated or truncated."""

    metadata = {"name": "countdown_v0", "render_modes": []}

    def __init__(self, rounds: int = 3, terminate: bool = False) -> None:
        self.possible_agents = ["a", "b"]
        self.rounds, self.terminate, self.render_mode = rounds, terminate, None
        self.observation_spaces = {a: spaces.Box(0, 10, (1,), np.float32) for a in "ab"}
        self.action_spaces = {a: spaces.Box(-1, 1, (1,), np.float32) for a in "ab"}

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    def _obs(self):
        return {a: np.array([self.t], np.float32) for a in self.agents}

    def reset(self, seed=None, options=None):
        self.t, self.agents = 0, list(self.possible_agents)
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions):
        self.t += 1
        end = self.t >= self.rounds
        obs = self._obs()
        terms = {a: end and self.terminate for a in self.agents}
        truncs = {a: end and not self.terminate for a in self.agents}
        rewards = {a: 1.0 for a in self.agents}
        infos = {a: {} for a in self.agents}
        if end:
            self.agents = []
        return obs, rewards, terms, truncs, infos


def _play(venv, steps: int):
    venv.seed(0)
    venv.reset()
    zeros = np.zeros((venv.num_envs, *venv.action_space.shape), np.float32)
    return [venv.step(zeros) for _ in range(steps)]


@pytest.mark.parametrize("terminate", [False, True])
def test_truncation_and_termination_are_told_apart(terminate):
    venv = supersuit_vec_env(functools.partial(Countdown, 3, terminate), n_games=2)
    steps = _play(venv, 3)
    for _, _, dones, infos in steps[:2]:
        assert not dones.any()
        assert not any(info["TimeLimit.truncated"] for info in infos)
    _, _, dones, infos = steps[2]
    assert dones.all() and len(infos) == 4  # 2 games x 2 agents
    for info in infos:
        assert info["TimeLimit.truncated"] is (not terminate)
        assert info["terminal_observation"][0] == 3.0  # the last step's, not the reset's


def test_the_colluding_game_bootstraps_at_its_time_limit(small_bank):
    game = functools.partial(
        ColludingParallelEnv, attackers="cav_1,cis_0", defense="none", bank=small_bank, max_rounds=3
    )
    venv = supersuit_vec_env(game, n_games=2)
    *_, (_, _, dones, infos) = _play(venv, 3)
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == venv.observation_space.shape
    venv.close()
