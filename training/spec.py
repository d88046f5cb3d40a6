"""TrainSpec: every choice of a stable-baselines3 training run, validated when it is built.

``train_attacker(spec)`` (training/train.py) runs a spec; ``train_attacker(defense=...,
attacker=..., ...)`` builds one from keywords first (``TrainSpec.create``), and ``conclave
train`` builds one from its options. A spec is frozen: ``dataclasses.replace(spec, seed=1)``
gives another run, validated again. Bad input raises ConfigError naming the field, before
anything is built or written.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.learned import SEARCH_ALGORITHMS
from conclave_env.errors import ConfigError
from training.curriculum import Curriculum, parse_curriculum
from training.envs import (
    DEFAULT_MAX_ROUNDS,
    check_algorithm,
    check_target,
    int_at_least,
    parse_attackers,
)
from training.threads import DEFAULT_TORCH_THREADS

#: how the environments of one attacker run: SB3's DummyVecEnv in this process, SubprocVecEnv
#: in worker processes, or one AttackerVectorEnv sharing one scene bank in this process
VEC_KINDS = ("dummy", "subproc", "batched")
DEFAULT_TIMESTEPS = 20_000
DEFAULT_OUT = Path("runs/attacker")


@dataclass(frozen=True)
class TrainSpec:
    """One training run of a learned attacker (stable-baselines3), every field validated.

    Game ``i``'s first episode is seeded ``seed + i`` and later episodes continue its stream;
    the algorithm is seeded with ``seed``: the same spec gives the same model.
    """

    #: the defense attacked: a registered name (conclave_env.defense.DEFENSES) or a Defense
    defense: Any = "conclave"
    #: the participant(s) one shared policy plays: "cav_1", "cav_1,cis_0" or a list (a tuple here)
    attacker: str | Sequence[str] = "cav_1"
    #: the stable-baselines3 algorithm: PPO, SAC, TD3, A2C or sb3-contrib's RecurrentPPO (an
    #: LSTM policy); the CEM search is search_attacker
    algorithm: str = "PPO"
    #: VecEnv steps over all slots; the last rollout may run past it (training.json says how far)
    timesteps: int = DEFAULT_TIMESTEPS
    #: parallel games; colluding attackers give each game one slot per attacker
    n_envs: int = 1
    #: one of VEC_KINDS ("subproc": call from under ``if __name__ == "__main__":``); colluders
    #: always run their games in this process
    vec: str = "dummy"
    #: the seed of the algorithm and of game i's first episode (seed + i)
    seed: int = 0
    #: the run's folder (model.zip, training.json, ...: training/files.py)
    out: str | os.PathLike = DEFAULT_OUT
    #: the scene bank folder (None: the cached default bank)
    bank: str | os.PathLike | None = None
    #: rounds (1 s each) per training episode
    max_rounds: int = DEFAULT_MAX_ROUNDS
    #: a progress bar and a line on what runs where
    progress: bool = True
    #: keyword arguments of the SB3 algorithm, over this env's defaults (default_algo_kwargs)
    algo_kwargs: Mapping[str, Any] | None = None
    #: timesteps between checkpoints (None: a tenth of the run)
    checkpoint_every: int | None = None
    #: timesteps between deterministic evaluations keeping best_model.zip (None: the
    #: checkpoint period; 0: never)
    eval_every: int | None = None
    #: fixed episodes of each periodic evaluation
    eval_episodes: int = 2
    #: SB3's TensorBoard logs, when the tensorboard package is installed
    tensorboard: bool = True
    #: torch threads in this process during the run (restored after)
    torch_threads: int = DEFAULT_TORCH_THREADS
    #: continue the model saved in ``out`` (its timestep count, curve, checkpoints and settings)
    resume: bool = False
    #: reward weights moving during training (training/curriculum.py), text or a Curriculum
    curriculum: str | Curriculum | None = None
    #: the timesteps the curriculum spans (None: the run's, a resumed run's earlier ones too)
    curriculum_timesteps: int | None = None
    #: the env's keyword arguments (faults, others, reward_weights, warmup_rounds, scene, ...)
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: the checked values replace the given ones once
        set_(self, "algorithm", _sb3_algorithm(self.algorithm))
        set_(self, "attacker", parse_attackers(self.attacker))
        set_(self, "timesteps", int_at_least("timesteps", self.timesteps, 1))
        set_(self, "n_envs", int_at_least("n_envs", self.n_envs, 1))
        if self.vec not in VEC_KINDS:
            raise ConfigError("vec", f"must be one of {VEC_KINDS}, got {self.vec!r}")
        set_(self, "seed", _seed(self.seed))
        set_(self, "max_rounds", int_at_least("max_rounds", self.max_rounds, 1))
        set_(self, "checkpoint_every", _optional_int("checkpoint_every", self.checkpoint_every, 1))
        set_(self, "eval_every", _optional_int("eval_every", self.eval_every, 0))
        set_(self, "eval_episodes", int_at_least("eval_episodes", self.eval_episodes, 1))
        set_(self, "torch_threads", int_at_least("torch_threads", self.torch_threads, 1))
        set_(self, "algo_kwargs", _optional_mapping("algo_kwargs", self.algo_kwargs))
        set_(self, "bank", _bank(self.bank))
        set_(self, "env_kwargs", _mapping("env_kwargs", self.env_kwargs))
        check_target(self.defense, self.attacker, self.env_kwargs)
        set_(self, "curriculum", parse_curriculum(self.curriculum, self.reward_weights))
        set_(
            self,
            "curriculum_timesteps",
            _optional_int("curriculum_timesteps", self.curriculum_timesteps, 1),
        )
        set_(self, "out", _path("out", self.out))
        for name in ("progress", "tensorboard", "resume"):
            set_(self, name, _flag(name, getattr(self, name)))

    @classmethod
    def create(cls, **options: Any) -> TrainSpec:
        """A spec from keywords: the fields by name, every other keyword goes to the env."""
        names = {f.name for f in dataclasses.fields(cls)} - {"env_kwargs"}
        given = {k: v for k, v in options.items() if k in names}
        env_kwargs = {k: v for k, v in options.items() if k not in names}
        return cls(**given, env_kwargs=env_kwargs)

    @property
    def attackers(self) -> tuple[str, ...]:
        """The attackers the shared policy plays."""
        return tuple(self.attacker)

    @property
    def colluding(self) -> bool:
        """Several attackers: CollusionVecEnv games instead of one Attacker-v1 per slot."""
        return len(self.attacker) > 1

    @property
    def slots(self) -> int:
        """The VecEnv's environments: games times attackers."""
        return self.n_envs * len(self.attacker)

    @property
    def checkpoint_period(self) -> int:
        """Timesteps between checkpoints: ``checkpoint_every`` or a tenth of the run."""
        if self.checkpoint_every is not None:
            return self.checkpoint_every
        return max(1, self.timesteps // 10)

    @property
    def eval_period(self) -> int:
        """Timesteps between periodic evaluations (0: none): ``eval_every`` or the
        checkpoint period."""
        return self.checkpoint_period if self.eval_every is None else self.eval_every

    @property
    def reward_weights(self) -> Any:
        """The env's reward weights as given (None: the standard ones)."""
        return self.env_kwargs.get("reward_weights")


def _sb3_algorithm(algorithm: Any) -> str:
    algorithm = check_algorithm(algorithm)
    if algorithm in SEARCH_ALGORITHMS:
        raise ConfigError(
            "algorithm",
            f"{algorithm} is a policy search, not a stable-baselines3 algorithm: use "
            "training.search.search_attacker (conclave train --algorithm CEM)",
        )
    return algorithm


def _seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError("seed", f"must be a non-negative integer, got {seed!r}")
    return int(seed)


def _optional_int(name: str, value: Any, low: int) -> int | None:
    return None if value is None else int_at_least(name, value, low)


def _mapping(name: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
        raise ConfigError(name, f"must be a mapping with str keys, got {type(value).__name__}")
    return dict(value)


def _optional_mapping(name: str, value: Any) -> dict[str, Any] | None:
    if value is not None and not isinstance(value, Mapping):
        raise ConfigError(name, f"must be a mapping, got {type(value).__name__}")
    return None if value is None else dict(value)


def _path(name: str, value: Any) -> Path:
    if not isinstance(value, str | os.PathLike) or not str(value):
        raise ConfigError(name, f"must be a folder path, got {value!r}")
    return Path(value)


def _bank(bank: Any) -> Path | None:
    if bank is None:
        return None
    bank = _path("bank", bank)
    if not bank.is_dir():
        raise ConfigError("bank", f"no scene bank folder at {bank}")
    return bank


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ConfigError(name, f"must be True or False, got {value!r}")
    return bool(value)
