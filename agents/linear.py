"""Open-loop attack policies: a constant action with a linear ramp over the episode.

A ``LinearAttack`` holds, for each attacker, two vectors over the 10 raw action components
(conclave_env/env/actions.py): ``base`` and ``ramp``. In a round whose progress is p
(observation index 4: 0 at the attack's first round, 1 after ``max_rounds``), the attacker
sends ``clip(base + ramp * p, -1, 1)``; the env's gate then applies, so a component whose value
stays inside the dead zone does nothing, and a search that starts near zero starts honest and
tries few perturbations at a time (the gate's reason, for a search as for PPO). Why this family:
the attacks that stay hidden longest against CONClave are consistent ones (a constant pose
offset, the scripted E14), which a per-round Gaussian exploration seldom produces; a policy
search over this family (training/search.py, ``--algorithm CEM``) explores whole consistent
attacks, and a ramp lets it grow an attack slowly. It reads nothing else of the observation.

Saved as JSON (``model.json``): ``{"algorithm": "CEM", "fields": [...], "attackers": {name:
{"base": [...], "ramp": [...]}}}``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.families import FAMILIES, register_family
from conclave_env.env.actions import ACTION_FIELDS, ACTION_SIZE
from conclave_env.errors import ConfigError

PROGRESS_INDEX = 4  # the observation's round progress (conclave_env/env/observation.py)


@register_family("linear")
@dataclass(frozen=True)
class LinearAttack:
    """Per attacker: raw action ``base + ramp * progress`` (arrays of shape (A, 10))."""

    attackers: tuple[str, ...]
    base: np.ndarray
    ramp: np.ndarray

    def __post_init__(self) -> None:
        for name in ("base", "ramp"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (len(self.attackers), ACTION_SIZE) or not np.isfinite(value).all():
                raise ConfigError(
                    name, f"must be finite, shape ({len(self.attackers)}, {ACTION_SIZE})"
                )
            object.__setattr__(self, name, value)

    @staticmethod
    def from_vector(attackers: Sequence[str], vector: np.ndarray) -> LinearAttack:
        """From a flat parameter vector: per attacker, base then ramp."""
        v = np.asarray(vector, dtype=np.float64).reshape(len(attackers), 2, ACTION_SIZE)
        return LinearAttack(tuple(attackers), v[:, 0], v[:, 1])

    def vector(self) -> np.ndarray:
        """The flat parameter vector (the inverse of ``from_vector``)."""
        return np.stack([self.base, self.ramp], axis=1).reshape(-1)

    def raw(self, attacker: str, progress: float) -> np.ndarray:
        """The raw action of ``attacker`` at round progress ``progress`` (float32)."""
        i = self.attackers.index(attacker)
        return np.clip(self.base[i] + self.ramp[i] * float(progress), -1.0, 1.0).astype(np.float32)

    def policy(self, attacker: str):
        """``policy(observation) -> raw action`` for one attacker."""
        if attacker not in self.attackers:
            raise ConfigError("attacker", f"{attacker!r} is not in the policy {self.attackers}")

        def act(observation: np.ndarray) -> np.ndarray:
            p = float(np.asarray(observation)[PROGRESS_INDEX])
            return self.raw(attacker, p)

        return act

    def to_json(self) -> dict:
        """The JSON form saved as ``model.json``."""
        return {
            "algorithm": "CEM",
            "fields": list(ACTION_FIELDS),
            "attackers": {
                a: {"base": self.base[i].tolist(), "ramp": self.ramp[i].tolist()}
                for i, a in enumerate(self.attackers)
            },
        }

    @staticmethod
    def from_json(data: Mapping) -> LinearAttack:
        """Parse the JSON form; ConfigError naming what is wrong. A model of the adaptive
        family (``"family": "adaptive"``, agents/adaptive.py, or any registered family's name,
        agents/families.py) is read by its own class."""
        if isinstance(data, Mapping) and data.get("family", "linear") != "linear":
            return FAMILIES.lookup(data["family"]).from_json(data)
        fields = data.get("fields") if isinstance(data, Mapping) else None
        if not isinstance(fields, list) or fields != list(ACTION_FIELDS):
            raise ConfigError("model", "not a linear attack of this action schema")
        entries = data.get("attackers")
        if not isinstance(entries, Mapping) or not entries:
            raise ConfigError("model.attackers", "must map attacker names to parameters")
        try:
            base = np.array([list(map(float, e["base"])) for e in entries.values()])
            ramp = np.array([list(map(float, e["ramp"])) for e in entries.values()])
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError("model.attackers", f"unreadable parameters: {exc}") from None
        return LinearAttack(tuple(entries), base, ramp)

    @staticmethod
    def is_model(path: str | Path) -> bool:
        """Whether ``path`` names a linear attack's file (a ``.json`` model)."""
        return Path(path).suffix == ".json"

    @staticmethod
    def load(path: str | Path) -> LinearAttack:
        """Read ``model.json``."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError("model", f"cannot read {path}: {exc}") from None
        return LinearAttack.from_json(data)
