"""Learned attackers as policies: a saved stable-baselines3 or sb3-contrib model (extra:
conclave-env[train]), or a linear attack found by policy search (``CEM``, agents/linear.py; no
extra needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from conclave_env.errors import ConfigError

#: algorithms of stable-baselines3 itself
SB3_CORE_ALGORITHMS = ("PPO", "SAC", "TD3", "A2C")
#: algorithms of sb3-contrib (installed with stable-baselines3 by conclave-env[train])
SB3_CONTRIB_ALGORITHMS = ("RecurrentPPO",)
#: every algorithm trained through stable-baselines3's API (training/train.py)
SB3_ALGORITHMS = SB3_CORE_ALGORITHMS + SB3_CONTRIB_ALGORITHMS
#: algorithms whose policy carries a hidden state from round to round within an episode
RECURRENT_ALGORITHMS = ("RecurrentPPO",)
SEARCH_ALGORITHMS = ("CEM",)  # training/search.py: a model.json of agents/linear.py
ALGORITHMS = SB3_ALGORITHMS + SEARCH_ALGORITHMS


def sb3_class(algorithm: str, field: str = "algorithm") -> Any:
    """The stable-baselines3 (or sb3-contrib) class of ``algorithm``; ConfigError naming
    ``field`` when it is not one of SB3_ALGORITHMS or its package is not installed."""
    if algorithm not in SB3_ALGORITHMS:
        raise ConfigError(field, f"must be one of {SB3_ALGORITHMS}, got {algorithm!r}")
    package = "sb3_contrib" if algorithm in SB3_CONTRIB_ALGORITHMS else "stable_baselines3"
    try:
        module = __import__(package)
    except ImportError:
        name = package.replace("_", "-")
        raise ConfigError(
            field, f"{algorithm} needs {name}: pip install 'conclave-env[train]'"
        ) from None
    return getattr(module, algorithm)


class LearnedPolicy:
    """Loads a saved SB3 model and acts with it: deterministically (the policy's mean) by
    default, or sampling its actions (``deterministic=False``, seeded through ``seed``).

    A recurrent model (``RecurrentPPO``) keeps its LSTM state from call to call: one policy
    plays one attacker in one episode at a time, and ``reset()`` starts the next episode from
    a fresh state (the constructor calls it; training/evaluation.py calls it at every reset;
    ``fork()`` gives another attacker its own state over the same model). For the other
    models ``reset()`` does nothing.

    A ``CEM`` model (model.json) is a deterministic linear attack of one or several attackers:
    ``attacker`` says which one this policy plays (default: its only one); ``deterministic``
    and ``seed`` do not change it."""

    def __init__(
        self,
        path: str | Path,
        algorithm: str = "PPO",
        deterministic: bool = True,
        seed: int | None = None,
        attacker: str | None = None,
    ) -> None:
        path = Path(path)
        if not path.exists() and not path.with_suffix(".zip").exists():
            raise ConfigError("attacker", f"no trained model at {path}")
        if algorithm not in ALGORITHMS:
            raise ConfigError("algorithm", f"must be one of {ALGORITHMS}, got {algorithm!r}")
        self.algorithm = algorithm
        self.deterministic = bool(deterministic)
        self._act = None
        if algorithm in SEARCH_ALGORITHMS:
            from agents.linear import LinearAttack

            attack = LinearAttack.load(path)
            if attacker is None and len(attack.attackers) != 1:
                raise ConfigError("attacker", f"{path} plays {attack.attackers}: name one")
            self.model = attack
            self._act = attack.policy(attacker or attack.attackers[0])
            self.reset()
            return
        self.model = sb3_class(algorithm, "attacker").load(str(path), device="cpu")
        if seed is not None:
            self.model.set_random_seed(int(seed))
        self.reset()

    @classmethod
    def from_model(cls, model: Any, algorithm: str, deterministic: bool = True) -> LearnedPolicy:
        """A policy over an SB3 model in memory (a periodic evaluation during training)."""
        if algorithm not in SB3_ALGORITHMS:
            raise ConfigError("algorithm", f"must be one of {SB3_ALGORITHMS}, got {algorithm!r}")
        policy = cls.__new__(cls)
        policy.algorithm = algorithm
        policy.deterministic = bool(deterministic)
        policy.model = model
        policy._act = None
        policy.reset()
        return policy

    @property
    def recurrent(self) -> bool:
        """Whether the policy carries a hidden state between the rounds of an episode."""
        return self.algorithm in RECURRENT_ALGORITHMS

    def reset(self) -> None:
        """Start a new episode: a recurrent policy's LSTM state back to its initial zeros."""
        self._state: tuple[np.ndarray, ...] | None = None
        self._episode_start = np.ones(1, dtype=bool)

    def fork(self) -> LearnedPolicy:
        """Another policy over the same model, with its own (fresh) recurrent state: one per
        attacker when several attackers share a recurrent model. Sampling draws from the
        model's one random stream."""
        other = type(self).__new__(type(self))
        other.__dict__.update(self.__dict__)
        other.reset()
        return other

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        if self._act is not None:
            return self._act(observation)
        if not self.recurrent:
            action, _ = self.model.predict(observation, deterministic=self.deterministic)
            return np.asarray(action, dtype=np.float32)
        action, self._state = self.model.predict(
            observation,
            state=self._state,
            episode_start=self._episode_start,
            deterministic=self.deterministic,
        )
        self._episode_start = np.zeros(1, dtype=bool)
        return np.asarray(action, dtype=np.float32)
