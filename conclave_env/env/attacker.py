"""Attacker views of the game: one attacker (Gymnasium) or several colluding ones (PettingZoo).

``conclave_env:Attacker-v1`` (AttackerEnv) is the single-agent Gymnasium view for
stable-baselines3: one learned attacker acts; every other participant is honest (zeros) or
follows a policy from ``others`` (a mapping agent -> callable(observation) -> action). Reward,
observation and action are the attacker's own from the parallel game.

ColludingParallelEnv is the PettingZoo ParallelEnv of several attackers acting together (CAVs
and CISs): its agents are only the attackers, every other participant is honest or follows
``others``. Each attacker sees only its own observation; their reward is the damage of all
attackers together minus each one's own penalty (conclave_env/env/outcome.py). SuperSuit's
vector wrappers and the training adapter (training/envs.py) take it as it is.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from conclave_env.env.parallel import RENDER_MODES, ConclaveParallelEnv
from conclave_env.errors import ConfigError, EpisodeError


class AttackerEnv(gymnasium.Env):
    """The game seen by one attacker."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 1}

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
        self.others = _check_others(self.game, [attacker], others)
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


def _check_others(game: ConclaveParallelEnv, attackers: Sequence[str], others) -> dict:
    others = dict(others or {})
    for name in others:
        if name not in game.possible_agents or name in attackers:
            raise ConfigError("others", f"not another participant: {name!r}")
    return others


class ColludingParallelEnv(ParallelEnv):
    """The game seen by several colluding attackers; the other participants act for themselves.

    ``attackers``: participant names (a comma-separated string works too); ``others`` and the
    remaining keywords as for AttackerEnv. ``state()`` is the whole game's state (every
    participant's observation, ``ConclaveParallelEnv.state``), for centralized critics (MAPPO,
    TorchRL's ``return_state``); ``state_space`` is its space.
    """

    metadata = {
        "name": "conclave_colluding_v1",
        "render_modes": list(RENDER_MODES),
        "is_parallelizable": True,
        "render_fps": 1,
    }

    def __init__(
        self,
        attackers: Sequence[str] | str = ("cav_1", "cis_0"),
        others: dict[str, Callable[[np.ndarray], np.ndarray]] | None = None,
        render_mode: str | None = None,
        **kwargs,
    ) -> None:
        if isinstance(attackers, str):
            attackers = [a.strip() for a in attackers.split(",") if a.strip()]
        attackers = list(attackers)
        self.game = ConclaveParallelEnv(render_mode=render_mode, **kwargs)
        if not attackers or len(set(attackers)) != len(attackers):
            raise ConfigError("attackers", f"need distinct participants, got {attackers!r}")
        unknown = [a for a in attackers if a not in self.game.possible_agents]
        if unknown:
            raise ConfigError("attackers", f"unknown participants {unknown}")
        self.others = _check_others(self.game, attackers, others)
        self.possible_agents = attackers
        self.agents: list[str] = []
        self.render_mode = render_mode
        self.observation_spaces = {a: self.game.observation_space(a) for a in attackers}
        self.action_spaces = {a: self.game.action_space(a) for a in attackers}
        self.state_space = self.game.state_space
        self._obs: dict[str, np.ndarray] = {}

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """An attacker's observation space (the same object at every call)."""
        return self.observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """An attacker's action space (the same object at every call)."""
        return self.action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self.observation_spaces:
            raise ConfigError(
                "agent",
                f"not an attacker of this game: {agent!r} (attackers: {self.possible_agents})",
            )
        return agent

    def state(self) -> np.ndarray:
        """The global state: every participant's last observation, concatenated (the game's)."""
        return self.game.state()

    def reset(self, seed: int | None = None, options: dict | None = None):
        self._obs, infos = self.game.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return {a: self._obs[a] for a in self.agents}, {a: infos[a] for a in self.agents}

    def step(self, actions: dict):
        if not self.agents:
            raise EpisodeError("step() after the episode ended: call reset()")
        unknown = set(actions) - set(self.agents)
        if unknown:  # another participant's action would silently replace its own policy
            raise ConfigError(
                "actions", f"actions for non-attackers or finished agents {sorted(unknown)}"
            )
        joint = {}
        for name, policy in self.others.items():
            joint[name] = policy(self._obs[name])
        joint.update(actions)
        self._obs, rewards, terms, truncs, infos = self.game.step(joint)
        keep = list(self.agents)
        if not self.game.agents:
            self.agents = []
        return tuple({a: d[a] for a in keep} for d in (self._obs, rewards, terms, truncs, infos))

    def copy(self) -> ColludingParallelEnv:
        """An independent copy of this game as it stands, at a fork's cost
        (``ConclaveParallelEnv.copy``)."""
        return copy.deepcopy(self, self.game.copy_memo())

    def render(self):
        return self.game.render()

    def close(self) -> None:
        self.game.close()
