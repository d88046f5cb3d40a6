"""Training learned attackers against a defense with stable-baselines3 (extra: conclave-env[train]).

from training.train import train_attacker, evaluate_attacker
model = train_attacker(defense="conclave", attacker="cav_1", timesteps=20_000, out="runs/ppo")
print(evaluate_attacker(model, defense="conclave", attacker="cav_1"))
"""

from __future__ import annotations

__all__ = ["evaluate_attacker", "train_attacker"]


def __getattr__(name: str):  # lazy: importing the package must not need torch
    if name in __all__:
        from training import train

        return getattr(train, name)
    raise AttributeError(f"module 'training' has no attribute {name!r}")
