"""``conclave_env:Attacker-v0``: the single-agent Gymnasium view for stable-baselines3.

One learned attacker acts; every other participant is honest (zeros) or follows a policy from
``others`` (a mapping agent -> callable(observation) -> action). Reward, observation and action
are the attacker's own from the parallel game.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium
import numpy as np

from conclave_env.env.parallel import ConclaveParallelEnv
from conclave_env.errors import ConfigError


class AttackerEnv(gymnasium.Env):
    """The game seen by one attacker."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(
        self,
        attacker: str = "cav_1",
        others: dict[str, Callable[[np.ndarray], np.ndarray]] | None = None,
        render_mode: str | None = None,
        **kwargs,
    ) -> None:
        self.game = ConclaveParallelEnv(render_mode=render_mode, **kwargs)
        if attacker not in self.game.possible_agents:
            raise ConfigError("attacker", f"unknown participant {attacker!r}")
        self.attacker = attacker
        self.others = dict(others or {})
        for name in self.others:
            if name not in self.game.possible_agents or name == attacker:
                raise ConfigError("others", f"not another participant: {name!r}")
        self.render_mode = render_mode
        self.observation_space = self.game.observation_space(attacker)
        self.action_space = self.game.action_space(attacker)
        self._obs: dict[str, np.ndarray] = {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._obs, infos = self.game.reset(seed=seed, options=options)
        return self._obs[self.attacker], infos[self.attacker]

    def step(self, action):
        actions = {self.attacker: action}
        for name, policy in self.others.items():
            actions[name] = policy(self._obs[name])
        self._obs, rewards, terms, truncs, infos = self.game.step(actions)
        a = self.attacker
        return self._obs[a], rewards[a], terms[a], truncs[a], infos[a]

    def render(self):
        return self.game.render()

    def close(self) -> None:
        self.game.close()
