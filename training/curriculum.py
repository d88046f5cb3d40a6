"""A curriculum over the reward weights: weights that move linearly during training.

Against CONClave every perturbation the defense catches costs ``caught`` (1) per round while
an uncaught small one adds 0.01-0.1, so a policy that starts honest learns to stay honest
(docs/results/attackers/README.md). A curriculum starts with a small penalty, so exploring
pays, and raises it to the env's standard weight by the end of the run.

Syntax (``conclave train --curriculum``): ``FIELD:START->END[@FRACTION]``, several joined by
commas. FIELD is a RewardWeights field (``position``, ``ghost``, ``dropped``, ``caught``;
``penalty`` names ``caught``); the weight goes linearly from START at timestep 0 to END at
FRACTION (default 0.75) of the run's timesteps, then stays at END. Example:
``caught:0.1->1.0@0.8``.

``curriculum_callback`` builds the SB3 callback (training/sb3/curriculum.py) that applies the
weights at every rollout start through ``VecEnv.env_method("set_reward_weights", ...)``;
DummyVecEnv and SubprocVecEnv reach ``AttackStats.set_reward_weights`` through the Gymnasium
wrappers, the colluding adapter (training/sb3/vec_envs.py, CollusionVecEnv) reaches its games'
``set_reward_weights``. Periodic and final evaluations build their own environments with the
standard weights, so results compare with runs trained without a curriculum.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from conclave_env.env.outcome import RewardWeights
from conclave_env.errors import ConfigError

FIELDS = tuple(f.name for f in fields(RewardWeights))  # position, ghost, dropped, caught
ALIASES = {"penalty": "caught"}
DEFAULT_FRACTION = 0.75
_NUMBER = r"[0-9]+(?:\.[0-9]*)?(?:[eE][-+]?[0-9]+)?"
_TERM = re.compile(
    rf"^\s*([a-z_]+)\s*:\s*({_NUMBER})\s*->\s*({_NUMBER})\s*(?:@\s*({_NUMBER}))?\s*$"
)


@dataclass(frozen=True)
class Ramp:
    """One weight moving linearly from ``start`` to ``end`` over ``fraction`` of the run."""

    field: str
    start: float
    end: float
    fraction: float = DEFAULT_FRACTION

    def value(self, progress: float) -> float:
        """The weight at ``progress`` (timesteps done / the run's timesteps, clipped to 0-1)."""
        if self.fraction <= 0:
            return self.end
        t = min(max(progress / self.fraction, 0.0), 1.0)
        return self.start + (self.end - self.start) * t

    def spec(self) -> str:
        return f"{self.field}:{self.start:g}->{self.end:g}@{self.fraction:g}"


@dataclass(frozen=True)
class Curriculum:
    """Ramps over some reward weights; the other weights keep ``base``'s values."""

    ramps: tuple[Ramp, ...]
    base: RewardWeights = RewardWeights()

    @staticmethod
    def parse(text: str, base: RewardWeights | Mapping[str, float] | None = None) -> Curriculum:
        """A curriculum from ``FIELD:START->END[@FRACTION],...``; ConfigError naming the part."""
        if not isinstance(text, str) or not text.strip():
            raise ConfigError("curriculum", f"need FIELD:START->END[@FRACTION], got {text!r}")
        ramps: list[Ramp] = []
        for part in text.split(","):
            m = _TERM.match(part)
            if m is None:
                raise ConfigError(
                    "curriculum", f"{part.strip()!r} is not FIELD:START->END[@FRACTION]"
                )
            name, start, end, fraction = m.groups()
            field = ALIASES.get(name, name)
            if field not in FIELDS:
                raise ConfigError(
                    "curriculum", f"unknown weight {name!r}; one of {list(FIELDS)} or 'penalty'"
                )
            if any(r.field == field for r in ramps):
                raise ConfigError("curriculum", f"weight {field!r} given twice")
            frac = DEFAULT_FRACTION if fraction is None else float(fraction)
            if not 0.0 <= frac <= 1.0:
                raise ConfigError("curriculum", f"fraction of {field!r} must be in [0, 1]: {frac}")
            ramps.append(Ramp(field, float(start), float(end), frac))
        return Curriculum(tuple(ramps), RewardWeights.create(base))

    def weights(self, progress: float) -> RewardWeights:
        """The reward weights at ``progress`` (0: the run's start, 1: its end)."""
        values = {f: getattr(self.base, f) for f in FIELDS}
        for ramp in self.ramps:
            values[ramp.field] = ramp.value(progress)
        return RewardWeights(**values)

    def spec(self) -> str:
        return ",".join(r.spec() for r in self.ramps)


def weights_dict(weights: RewardWeights) -> dict[str, float]:
    """The weights as a plain mapping (picklable for worker processes, JSON for records)."""
    return {f: float(getattr(weights, f)) for f in FIELDS}


def curriculum_callback(curriculum: Curriculum, total_timesteps: int, record: dict | None = None):
    """An SB3 callback applying ``curriculum`` over ``total_timesteps`` (the run's, counted from
    timestep 0, so a resumed run continues the schedule). With ``record`` (the run's
    training.json dict) every change is appended to ``record["curriculum_steps"]``. The class,
    CurriculumCallback, is in training/sb3/curriculum.py (needs stable-baselines3)."""
    from training.sb3.curriculum import CurriculumCallback

    return CurriculumCallback(curriculum, total_timesteps, record)


def parse_curriculum(value: Any, base: Any = None) -> Curriculum | None:
    """None, a Curriculum, or its text form as a Curriculum (``train_attacker(curriculum=)``)."""
    if value is None or isinstance(value, Curriculum):
        return value
    return Curriculum.parse(value, base)
