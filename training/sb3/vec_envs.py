"""The VecEnv adapters of training (SB3's VecEnv API; training/envs.py builds them).

``CollusionVecEnv`` is the adapter for colluding attackers with one shared policy: each of
``n_games`` games (conclave_env/env/attacker.py, ColludingParallelEnv) contributes one VecEnv
slot per attacker, so SB3 sees ``n_games * len(attackers)`` environments, each observing and
acting as one attacker only. It seeds game ``g`` with ``seed + g`` (SB3's ``VecEnv.seed``),
resets a game when its episode ends (the slot's info then holds ``terminal_observation``) and
adds ``info["attack"]`` (caught fraction, picture error) at each episode's end, like
AttackStats. ``GymnasiumVecEnv`` puts a Gymnasium vector env that autoresets in the same step
behind SB3's API (``training.envs.gymnasium_vec_env`` checks it first).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from conclave_env.errors import ConfigError
from training.envs import EpisodeTally


class CollusionVecEnv(VecEnv):
    """SB3 VecEnv: one slot per (game, attacker); one shared policy plays every attacker."""

    def __init__(self, factories: Sequence[Callable[[], Any]]) -> None:
        self.games = [f() for f in factories]
        self.attackers = list(self.games[0].possible_agents)
        self.k = len(self.attackers)
        first = self.attackers[0]
        space = self.games[0].observation_space(first)
        super().__init__(len(self.games) * self.k, space, self.games[0].action_space(first))
        self._game_seeds: list[int | None] = [None] * len(self.games)
        self._obs = [dict() for _ in self.games]
        self._tallies = [[EpisodeTally() for _ in range(self.k)] for _ in self.games]
        self._actions = None

    def seed(self, seed: int | None = None):
        if seed is None:
            seed = int(np.random.default_rng().integers(2**31 - 1))
        self._game_seeds = [seed + g for g in range(len(self.games))]
        return [s for s in self._game_seeds for _ in range(self.k)]

    def _reset_game(self, g: int) -> dict:
        obs, infos = self.games[g].reset(seed=self._game_seeds[g])
        self._game_seeds[g] = None  # later episodes continue the game's stream
        self._obs[g] = obs
        self._tallies[g] = [EpisodeTally() for _ in range(self.k)]
        return infos

    def _stack(self) -> np.ndarray:
        return np.stack([self._obs[g][a] for g in range(len(self.games)) for a in self.attackers])

    def reset(self):
        self.reset_infos = []
        for g in range(len(self.games)):
            infos = self._reset_game(g)
            self.reset_infos.extend(infos[a] for a in self.attackers)
        return self._stack()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        out_infos: list[dict] = []
        for g, game in enumerate(self.games):
            rows = self._actions[g * self.k : (g + 1) * self.k]
            acts = dict(zip(self.attackers, rows, strict=True))
            obs, rew, terms, truncs, infos = game.step(acts)
            done = any(terms.values()) or any(truncs.values())
            for j, a in enumerate(self.attackers):
                i = g * self.k + j
                rewards[i] = rew[a]
                dones[i] = done
                info = dict(infos[a])
                self._tallies[g][j].add(info)
                if done:
                    info["attack"] = self._tallies[g][j].summary()
                    info["terminal_observation"] = obs[a]
                    info["TimeLimit.truncated"] = bool(truncs[a]) and not terms[a]
                out_infos.append(info)
            self._obs[g] = obs
            if done:
                self._reset_game(g)
        return self._stack(), rewards, dones, out_infos

    def close(self) -> None:
        for game in self.games:
            game.close()

    def _targets(self, indices) -> list:
        if indices is None:
            indices = range(self.num_envs)
        elif isinstance(indices, int):
            indices = [indices]
        return [self.games[i // self.k] for i in indices]

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(game, attr_name) for game in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for game in self._targets(indices):
            setattr(game, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list:
        return [getattr(g, method_name)(*args, **kwargs) for g in self._targets(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._targets(indices)]


_FINAL_KEYS = frozenset({"final_obs", "_final_obs", "final_info", "_final_info"})


def _unbatch(infos: dict, i: int) -> dict:
    """Game ``i``'s info dict from Gymnasium's batched infos (dict of arrays, ``_key`` masks).

    A key's mask is ``_key``: a key starting with "_" is a mask only where the key it masks is
    there too. An entry stacked in a numeric array (Gymnasium does so when the games agree on
    its type) comes back as a Python scalar, a row of a stacked array as that row; an entry of
    an object array is the game's own object.
    """
    out: dict = {}
    for key, value in infos.items():
        if key.startswith("_") and key[1:] in infos:
            continue
        mask = infos.get(f"_{key}")
        if mask is not None and not mask[i]:
            continue
        if isinstance(value, dict):
            out[key] = _unbatch(value, i)
        elif isinstance(value, np.ndarray) and value.dtype != object:
            out[key] = value[i].item() if value.ndim == 1 else value[i].copy()
        elif isinstance(value, np.ndarray):
            out[key] = value[i]
        else:
            out[key] = value
    return out


class GymnasiumVecEnv(VecEnv):
    """SB3's VecEnv API over a Gymnasium vector env (``gymnasium_vec_env``)."""

    def __init__(self, vec: Any) -> None:
        self.vector_env = vec
        self.envs = vec.envs
        super().__init__(vec.num_envs, vec.single_observation_space, vec.single_action_space)
        self._actions = None

    def reset(self):
        options = self._options if any(self._options) else None
        seeds = list(self._seeds)
        self._reset_seeds()
        self._reset_options()  # used once, as DummyVecEnv does, even if refused below
        if options is not None and len({repr(o) for o in options}) > 1:
            # Gymnasium's vector reset takes one options dict for all its games
            raise ConfigError("options", "one reset option dict for every game")
        obs, infos = self.vector_env.reset(
            seed=seeds, options=None if options is None else options[0]
        )
        self.reset_infos = [_unbatch(infos, i) for i in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, rewards, terms, truncs, infos = self.vector_env.step(self._actions)
        dones = terms | truncs
        final_obs = infos.get("final_obs")
        final_info = infos.get("final_info", {})
        out: list[dict] = []
        for i in range(self.num_envs):
            if dones[i]:
                info = _unbatch(final_info, i)
                info["terminal_observation"] = final_obs[i]
                self.reset_infos[i] = _unbatch(
                    {k: v for k, v in infos.items() if k not in _FINAL_KEYS}, i
                )
            else:
                info = _unbatch(infos, i)
            info["TimeLimit.truncated"] = bool(truncs[i] and not terms[i])
            out.append(info)
        return obs, rewards.astype(np.float32), dones.astype(bool), out

    def close(self) -> None:
        self.vector_env.close()

    def _targets(self, indices) -> list:
        if indices is None:
            indices = range(self.num_envs)
        elif isinstance(indices, int):
            indices = [indices]
        return [self.envs[i] for i in indices]

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [env.get_wrapper_attr(attr_name) for env in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for env in self._targets(indices):  # on the outermost wrapper, as DummyVecEnv
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list:
        return [
            env.get_wrapper_attr(method_name)(*args, **kwargs) for env in self._targets(indices)
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [is_wrapped(env, wrapper_class) for env in self._targets(indices)]

    def get_images(self) -> list:
        if self.render_mode != "rgb_array":  # as DummyVecEnv: nothing to draw
            warnings.warn(
                f"the render mode is {self.render_mode}, not rgb_array: no images",
                stacklevel=2,
            )
            return [None for _ in self.envs]
        return [env.render() for env in self.envs]
