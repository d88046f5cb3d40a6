"""Batched ``Attacker-v1``: several games stepped in one process, for training.

``gymnasium.make_vec("conclave_env:Attacker-v1", num_envs=4, defense="conclave")`` builds an
AttackerVectorEnv (the id's ``vector_entry_point``): ``num_envs`` AttackerEnv games in this
process, stepped one after another, with Gymnasium's vector API (batched observations, rewards
and flags; infos as a dict of arrays with ``_key`` masks; autoreset ``NextStep`` by default,
``SameStep`` on request). Reset with ``seed=s`` seeds game ``i`` with ``s + i``, as Gymnasium's
SyncVectorEnv does, so its results are those of stepping the games one by one (tested).

What batching buys here: no worker processes, no pickling of observations and infos, and one
copy of the recorded scene bank shared by every game (each environment built on its own loads
the bank again). The games themselves are not fused into one array program: a round's work is
a few hundred small arrays (6 participants, about a dozen vehicles) and the protocol's
cryptography, so stacking them across games does not pay; run several processes (SB3's
SubprocVecEnv, ``conclave train --vec subproc``) to use several cores. stable-baselines3 trains
on this class through ``training.envs.gymnasium_vec_env`` (``conclave train --vec batched``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import fields
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from conclave_env.config import ScenarioConfig
from conclave_env.errors import ConfigError
from conclave_env.scene.bank import BankSpec, SceneBank


def _shared_bank(kwargs: dict[str, Any]) -> SceneBank | None:
    """One SceneBank for every game: the given folder, or the default bank of the config."""
    bank = kwargs.get("bank")
    if isinstance(bank, str | Path):
        return SceneBank(Path(bank))
    if bank is not None or kwargs.get("scene", "bank") != "bank":
        return bank
    names = {f.name for f in fields(ScenarioConfig)} - {"extra"}
    config = ScenarioConfig.create(**{k: v for k, v in kwargs.items() if k in names})
    return SceneBank.default(BankSpec.for_config(config))


def _game(attacker: str, kwargs: dict[str, Any], wrappers: tuple[Callable, ...] = ()):
    from conclave_env.env.attacker import AttackerEnv

    env = AttackerEnv(attacker=attacker, **kwargs)
    for wrap in wrappers:  # innermost first, as gymnasium.make_vec applies its ``wrappers``
        env = wrap(env)
    return env


class AttackerVectorEnv(SyncVectorEnv):
    """``num_envs`` Attacker-v1 games in one process sharing one scene bank.

    Arguments: ``num_envs``; ``attacker`` (the learned participant, as for AttackerEnv);
    ``autoreset_mode`` ("NextStep", the Gymnasium default, or "SameStep"); ``copy`` (return
    copies of the batched observations, Gymnasium's default); ``wrappers`` (callables applied
    to each game in order, innermost first, as ``gymnasium.make_vec``'s ``wrappers`` in sync
    mode: make_vec itself refuses them with a ``vector_entry_point``, so build this class to
    use them); every other keyword goes to each game (``defense``, ``bank``, ``faults``,
    ``max_rounds``, ScenarioConfig fields...). A Defense object is deep-copied per game: it
    holds state.
    """

    def __init__(
        self,
        num_envs: int = 2,
        attacker: str = "cav_1",
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        copy: bool = True,
        wrappers: Sequence[Callable] = (),
        **kwargs: Any,
    ) -> None:
        import copy as _copy

        from conclave_env.defense import Defense

        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ConfigError("num_envs", f"must be an integer >= 1, got {num_envs!r}")
        kwargs.pop("max_episode_steps", None)  # make_vec passes the spec's; max_rounds rules
        kwargs["bank"] = _shared_bank(kwargs)
        factories = []
        for _ in range(num_envs):
            game_kwargs = dict(kwargs)
            if isinstance(game_kwargs.get("defense"), Defense):
                game_kwargs["defense"] = _copy.deepcopy(game_kwargs["defense"])
            factories.append(partial(_game, attacker, game_kwargs, tuple(wrappers)))
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ConfigError(
                "autoreset_mode", f"'NextStep' or 'SameStep', got {autoreset_mode!r}"
            ) from None
        if mode == AutoresetMode.DISABLED:
            raise ConfigError("autoreset_mode", "'NextStep' or 'SameStep', not 'Disabled'")
        super().__init__(factories, copy=copy, autoreset_mode=mode)
        self.attacker = attacker

    def _add_info(self, vector_infos: dict, env_info: dict, env_num: int) -> dict:
        """Gymnasium's dict-of-arrays infos, with arrays kept whole in object arrays.

        Gymnasium stacks an array-valued info assuming every game gives the same shape; the
        fused tracks differ from game to game, so each game's array is one object entry here.
        A numeric entry is stacked in an array of its type, as Gymnasium does, while the games
        agree on the type; where they do not (a float in one game, None or an int in another:
        an empty picture's ``rmse_m`` is None) the entry becomes an object array holding each
        game's value as given, never a cast (None would become nan, a float an int).
        """
        for key, value in env_info.items():
            if isinstance(value, dict):
                batch = self._add_info(vector_infos.get(key, {}), value, env_num)
            else:
                batch = vector_infos.get(key)
                numeric = type(value) in (int, float, bool) or isinstance(value, np.number)
                if batch is None:
                    batch = (
                        np.zeros(self.num_envs, dtype=type(value))
                        if numeric
                        else np.full(self.num_envs, None, dtype=object)
                    )
                elif batch.dtype != object and not (
                    numeric and np.dtype(type(value)) == batch.dtype
                ):
                    batch = batch.astype(object)  # the games disagree on the type
                batch[env_num] = value
            mask = vector_infos.get(f"_{key}")
            if mask is None:
                mask = np.zeros(self.num_envs, dtype=bool)
            mask[env_num] = True
            vector_infos[key], vector_infos[f"_{key}"] = batch, mask
        return vector_infos


def make_vector_env(num_envs: int = 2, **kwargs: Any) -> AttackerVectorEnv:
    """The ``vector_entry_point`` of ``Attacker-v1`` (gymnasium.make_vec)."""
    return AttackerVectorEnv(num_envs=num_envs, **kwargs)
