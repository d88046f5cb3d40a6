"""Learned attackers: a saved stable-baselines3 model as a policy (extra: conclave-env[train])."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from conclave_env.errors import ConfigError

ALGORITHMS = ("PPO", "SAC", "TD3", "A2C")


class LearnedPolicy:
    """Loads a saved SB3 model and acts with it: deterministically (the policy's mean) by
    default, or sampling its actions (``deterministic=False``, seeded through ``seed``)."""

    def __init__(
        self,
        path: str | Path,
        algorithm: str = "PPO",
        deterministic: bool = True,
        seed: int | None = None,
    ) -> None:
        path = Path(path)
        if not path.exists() and not path.with_suffix(".zip").exists():
            raise ConfigError("attacker", f"no trained model at {path}")
        if algorithm not in ALGORITHMS:
            raise ConfigError("algorithm", f"must be one of {ALGORITHMS}, got {algorithm!r}")
        try:
            import stable_baselines3 as sb3
        except ImportError:
            raise ConfigError(
                "attacker",
                "learned attackers need stable-baselines3: pip install 'conclave-env[train]'",
            ) from None
        self.model = getattr(sb3, algorithm).load(str(path), device="cpu")
        self.deterministic = bool(deterministic)
        if seed is not None:
            self.model.set_random_seed(int(seed))

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(observation, deterministic=self.deterministic)
        return np.asarray(action, dtype=np.float32)
