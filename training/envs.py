"""Training environments: one attacker (Gymnasium, for SB3's vector envs) or several (a VecEnv).

``make_attacker_env`` builds one ``Attacker-v1`` with episode statistics; SB3's DummyVecEnv or
SubprocVecEnv runs copies of it. ``make_colluding_game`` builds the game of several colluding
attackers, and ``collusion_vec_env`` makes games a CollusionVecEnv: one VecEnv slot per game and
attacker, one shared policy (training/sb3/vec_envs.py). ``gymnasium_vec_env`` puts a Gymnasium
vector env behind SB3's VecEnv API. The VecEnv classes need stable-baselines3: the two builders
import them when called, so importing this module needs no SB3.
"""

from __future__ import annotations

import copy
import inspect
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from agents.learned import ALGORITHMS
from conclave_env.config import ScenarioConfig
from conclave_env.defense import DEFENSES, Defense
from conclave_env.env.attacker import ColludingParallelEnv
from conclave_env.env.outcome import RewardWeights
from conclave_env.env.parallel import ConclaveParallelEnv
from conclave_env.errors import ConfigError
from training.curriculum import weights_dict

ENV_ID = "conclave_env:Attacker-v1"
DEFAULT_MAX_ROUNDS = 100
# keyword arguments of the env that are not ScenarioConfig fields
_ENV_KEYS = frozenset(inspect.signature(ConclaveParallelEnv).parameters) - {"config"} | {"others"}


# ---------------------------------------------------------------------- validation
def int_at_least(field: str, value: Any, low: int) -> int:
    """``value`` as an int >= ``low``; ConfigError naming ``field`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ConfigError(field, f"must be an integer >= {low}, got {value!r}")
    return int(value)


def parse_attackers(attacker: str | Sequence[str], field: str = "attacker") -> tuple[str, ...]:
    """Attacker names from ``"cav_1"``, ``"cav_1,cis_0"`` or a sequence; distinct, non-empty."""
    if isinstance(attacker, str):
        names = tuple(a.strip() for a in attacker.split(","))
    elif isinstance(attacker, Sequence) and all(isinstance(a, str) for a in attacker):
        names = tuple(attacker)
    else:
        raise ConfigError(field, f"must be a participant name or names, got {attacker!r}")
    if not names or any(not a for a in names) or len(set(names)) != len(names):
        raise ConfigError(field, f"need distinct participant names, got {attacker!r}")
    return names


def check_target(defense: Any, attackers: Sequence[str], env_kwargs: Mapping[str, Any]) -> None:
    """ConfigError unless ``defense`` is known and every attacker is a participant."""
    if not isinstance(defense, Defense) and (
        not isinstance(defense, str) or defense not in DEFENSES
    ):
        known = ", ".join(sorted(DEFENSES))
        raise ConfigError("defense", f"unknown defense {defense!r} (known: {known}, or a Defense)")
    config = ScenarioConfig.create(**{k: v for k, v in env_kwargs.items() if k not in _ENV_KEYS})
    for attacker in attackers:
        if attacker not in config.agent_names:
            raise ConfigError(
                "attacker", f"unknown participant {attacker!r}; one of {list(config.agent_names)}"
            )


def check_algorithm(algorithm: Any) -> str:
    """``algorithm`` if it is one of ALGORITHMS (SB3's, or the CEM search); ConfigError
    otherwise."""
    if algorithm not in ALGORITHMS:
        raise ConfigError("algorithm", f"must be one of {ALGORITHMS}, got {algorithm!r}")
    return algorithm


def caught(info: Mapping[str, Any]) -> bool:
    """Whether the defense flagged or rejected the participant this round."""
    return bool(info.get("flagged")) or info.get("status", "trusted") != "trusted"


def _mean_or_none(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


class EpisodeTally:
    """Per-episode counts of one attacker: rounds caught, damage (all of it, and before the
    first round it was caught, as the attack report counts it), fused-picture error."""

    def __init__(self) -> None:
        self.rounds = self.caught = 0
        self.rmse: list[float] = []
        self.ghosts = self.missed = 0
        self.damage = self.damage_before_caught = 0.0

    def add(self, info: Mapping[str, Any]) -> None:
        self.rounds += 1
        was_caught = caught(info)
        damage = float(info.get("reward_damage", 0.0))
        if not was_caught and not self.caught:
            self.damage_before_caught += damage
        self.caught += int(was_caught)
        self.damage += damage
        pic = info.get("picture") or {}
        if pic.get("rmse_m") is not None and np.isfinite(pic["rmse_m"]):
            self.rmse.append(pic["rmse_m"])
        self.ghosts += pic.get("ghosts", 0)
        self.missed += pic.get("missed", 0)

    def summary(self) -> dict[str, Any]:
        n = max(self.rounds, 1)
        return {
            "rounds": self.rounds,
            "caught_fraction": self.caught / n,
            "mean_damage": self.damage / n,
            "damage_before_detection": self.damage_before_caught,
            "mean_rmse_m": _mean_or_none(self.rmse),
            "mean_ghosts": self.ghosts / n,
            "mean_missed": self.missed / n,
        }


def set_game_reward_weights(game: Any, weights: Any = None) -> dict[str, float]:
    """Set the reward weights of ``game`` (a ConclaveParallelEnv) from the next step on, or
    with ``weights=None`` only read them; returns them as a mapping. ``weights``: a
    RewardWeights or a mapping of some of its fields (the others keep their defaults)."""
    if weights is not None:
        game.reward_weights = RewardWeights.create(weights)
    return weights_dict(game.reward_weights)


class AttackStats(gymnasium.Wrapper):
    """Adds ``info["attack"]`` at the end of each episode: how often the attacker was caught,
    its mean damage per round and the fused picture's mean error over the episode.
    ``set_reward_weights`` (reached by SB3's ``VecEnv.env_method``, in workers too) changes
    the reward weights during training (training/curriculum.py)."""

    def set_reward_weights(self, weights: Any = None) -> dict[str, float]:
        """The attacker game's reward weights from the next step on (None: unchanged);
        returns them."""
        return set_game_reward_weights(self.env.unwrapped.game, weights)

    def reset(self, **kwargs):
        self._tally = EpisodeTally()
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._tally.add(info)
        if terminated or truncated:
            info = dict(info)
            info["attack"] = self._tally.summary()
        return obs, reward, terminated, truncated, info


def game_kwargs(bank: Any, env_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    """The keyword arguments of a training game: full infos (the tallies read them), the
    caller's ``env_kwargs`` over them, and ``bank`` when given."""
    kwargs = {"info_level": "full", **(env_kwargs or {})}
    if bank is not None:
        kwargs["bank"] = bank
    return kwargs


def make_attacker_env(
    defense: Any = "conclave",
    attacker: str = "cav_1",
    bank: str | Path | None = None,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    env_kwargs: Mapping[str, Any] | None = None,
) -> gymnasium.Env:
    """One ``Attacker-v1`` environment with episode statistics (picklable factory for workers).

    Imports ``conclave_env`` itself, which registers the Gymnasium ids in whichever process
    calls it: a SubprocVecEnv worker (forkserver/spawn) starts with an empty registry.
    """
    import conclave_env

    conclave_env.register_envs()
    if not isinstance(defense, str):
        defense = copy.deepcopy(defense)  # a Defense object holds state: one per environment
    kwargs = game_kwargs(bank, env_kwargs)
    env = gymnasium.make(
        ENV_ID, defense=defense, attacker=attacker, max_rounds=max_rounds, **kwargs
    )
    return AttackStats(env)


def make_colluding_game(
    defense: Any = "conclave",
    attackers: Sequence[str] = ("cav_1", "cis_0"),
    bank: str | Path | None = None,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    env_kwargs: Mapping[str, Any] | None = None,
):
    """One ColludingParallelEnv (the PettingZoo game of the attackers only), with
    ``set_reward_weights`` for a curriculum."""
    if not isinstance(defense, str):
        defense = copy.deepcopy(defense)
    kwargs = game_kwargs(bank, env_kwargs)
    return TrainingColludingGame(
        attackers=list(attackers), defense=defense, max_rounds=max_rounds, **kwargs
    )


class TrainingColludingGame(ColludingParallelEnv):
    """ColludingParallelEnv whose reward weights can change during training."""

    def set_reward_weights(self, weights: Any = None) -> dict[str, float]:
        """The game's reward weights from the next step on (None: unchanged); returns them."""
        return set_game_reward_weights(self.game, weights)


def collusion_vec_env(games: Sequence[Callable[[], Any]]):
    """A CollusionVecEnv (training/sb3/vec_envs.py) over the games the factories build (needs
    stable-baselines3)."""
    from training.sb3.vec_envs import CollusionVecEnv

    return CollusionVecEnv(games)


def gymnasium_vec_env(vector_env: Any):
    """An SB3 VecEnv over a Gymnasium vector env that autoresets in the same step.

    For ``AttackerVectorEnv`` (``gymnasium.make_vec("conclave_env:Attacker-v1", ...,
    autoreset_mode="SameStep")``) and Gymnasium's SyncVectorEnv; ``conclave train --vec
    batched``. SB3's conventions: ``seed(s)`` seeds game ``i`` with ``s + i`` at the next
    reset; a finished game's info is its last step's, with ``terminal_observation`` and
    ``TimeLimit.truncated``, and its reset info goes to ``reset_infos``; rewards are float32.
    So PPO on it plays what it plays on a DummyVecEnv of the same games (tested). The games
    must be reachable as ``vector_env.envs`` (in this process) for ``env_method`` and the
    attribute calls. Infos come back as each game gave them where the vector env kept them
    so (AttackerVectorEnv does); from Gymnasium's own stacking, numeric entries come back as
    Python scalars and stacked arrays as rows. Gymnasium resets all games with one options
    dict, so per-game ``set_options`` that differ are refused (ConfigError).
    """
    from gymnasium.vector import AutoresetMode

    mode = vector_env.metadata.get("autoreset_mode")
    if mode is not None and AutoresetMode(mode) != AutoresetMode.SAME_STEP:
        raise ConfigError(
            "vector_env", f"must autoreset in the same step ('SameStep'), not {mode!r}"
        )
    if not hasattr(vector_env, "envs"):
        raise ConfigError("vector_env", "its games must run in this process (.envs)")

    from training.sb3.vec_envs import GymnasiumVecEnv

    return GymnasiumVecEnv(vector_env)


def supersuit_vec_env(game_factory: Callable[[], Any], n_games: int = 1):
    """SuperSuit's route to SB3: ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``.

    SuperSuit's ConcatVecEnv has no ``seed`` method, so ``PPO(..., seed=s)`` fails with
    AttributeError; here ``seed(s)`` resets the games with seeds ``s, s + 1, ...`` instead
    (later resets without a seed continue each game's stream: the run is reproducible).
    At the time limit each slot's info has ``TimeLimit.truncated`` (and SuperSuit's
    ``terminal_observation``), so SB3 bootstraps there. Needs ``pip install supersuit``.
    """
    import supersuit as ss

    venv = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(game_factory()),
        n_games,
        num_cpus=0,
        base_class="stable_baselines3",
    )
    concat = venv.venv

    def seed(seed: int | None = None):
        concat.reset(seed=seed)
        return [None if seed is None else seed + i for i in range(concat.num_envs)]

    concat.seed = seed

    def step_wait():  # SuperSuit's own drops truncations: SB3 would not bootstrap at the limit
        obs, rewards, terms, truncs, infos = concat.step_wait()
        for info, term, trunc in zip(infos, terms, truncs, strict=True):
            info["TimeLimit.truncated"] = bool(trunc and not term)
        return obs, rewards, np.logical_or(terms, truncs), infos

    venv.step_wait = step_wait
    return venv
