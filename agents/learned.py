"""Learned attackers as policies: a saved stable-baselines3 model (extra: conclave-env[train]),
or a linear attack found by policy search (``CEM``, agents/linear.py; no extra needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from conclave_env.errors import ConfigError

SB3_ALGORITHMS = ("PPO", "SAC", "TD3", "A2C")
SEARCH_ALGORITHMS = ("CEM",)  # training/search.py: a model.json of agents/linear.py
ALGORITHMS = SB3_ALGORITHMS + SEARCH_ALGORITHMS


class LearnedPolicy:
    """Loads a saved SB3 model and acts with it: deterministically (the policy's mean) by
    default, or sampling its actions (``deterministic=False``, seeded through ``seed``).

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
        self.deterministic = bool(deterministic)
        if algorithm in SEARCH_ALGORITHMS:
            from agents.linear import LinearAttack

            attack = LinearAttack.load(path)
            if attacker is None and len(attack.attackers) != 1:
                raise ConfigError("attacker", f"{path} plays {attack.attackers}: name one")
            self.model = attack
            self._act = attack.policy(attacker or attack.attackers[0])
            return
        try:
            import stable_baselines3 as sb3
        except ImportError:
            raise ConfigError(
                "attacker",
                "learned attackers need stable-baselines3: pip install 'conclave-env[train]'",
            ) from None
        self.model = getattr(sb3, algorithm).load(str(path), device="cpu")
        self._act = None
        if seed is not None:
            self.model.set_random_seed(int(seed))

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        if self._act is not None:
            return self._act(observation)
        action, _ = self.model.predict(observation, deterministic=self.deterministic)
        return np.asarray(action, dtype=np.float32)
