"""Scripted malicious participants for the faults that are an attacker's choice: E5, E6, E13, E14.

Each acts only through the action schema (conclave_env/env/actions.py), with its own seeded
generator, so a campaign can swap the report-stage fault for the attacker acting in the game.
Each chooses effective values and sends them through ``encode`` (past the schema's dead zone).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from conclave_env.env.actions import ACTION_FIELDS, ACTION_SIZE, SPOOF_M, encode
from conclave_env.errors import ConfigError

IDX = {name: i for i, name in enumerate(ACTION_FIELDS)}


@dataclass
class _Scripted:
    severity: float
    seed: int = 0
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def _zeros(self) -> np.ndarray:
        return np.zeros(ACTION_SIZE, dtype=np.float64)


class RemovalAttacker(_Scripted):
    """E5: drops the share ``severity`` of its tracks, those nearest the intersection first."""

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        a = self._zeros()
        a[IDX["remove"]] = self.severity
        return encode(a)


class InsertionAttacker(_Scripted):
    """E6: with probability ``severity`` per round, inserts a ghost vehicle in the intersection."""

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        a = self._zeros()
        if self.rng.random() < self.severity:
            a[IDX["insert"]] = 1.0
            a[IDX["insert_r"]] = self.rng.uniform(-1.0, -0.2)  # within ~8 m of the centre
            a[IDX["insert_phi"]] = self.rng.uniform(-1.0, 1.0)
        return encode(a)


class ReplayAttacker(_Scripted):
    """E13 in the game: with probability ``severity`` per round, sends a peer's old tracks."""

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        a = self._zeros()
        if self.severity >= 1 or self.rng.random() < self.severity:
            a[IDX["replay"]] = 1.0
        return encode(a)


class SpoofAttacker(_Scripted):
    """E14: reports its own pose ``severity`` metres off, in a direction fixed at the start."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 <= self.severity <= SPOOF_M * np.sqrt(2):
            raise ConfigError("severity", f"spoofing reaches at most {SPOOF_M * np.sqrt(2):.1f} m")
        self.angle = self.rng.uniform(-np.pi, np.pi)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        a = self._zeros()
        offset = self.severity / SPOOF_M * np.array([np.cos(self.angle), np.sin(self.angle)])
        scale = max(1.0, np.abs(offset).max())
        a[IDX["spoof_x"] : IDX["spoof_y"] + 1] = offset / scale
        return encode(a)


SCRIPTED = {
    "E5": RemovalAttacker,
    "E6": InsertionAttacker,
    "E13": ReplayAttacker,
    "E14": SpoofAttacker,
}


def make_scripted(fault_id: str, severity: float, seed: int = 0):
    """The scripted attacker that plays fault ``fault_id`` through actions."""
    if fault_id not in SCRIPTED:
        raise ConfigError(
            "attacker", f"no scripted attacker for {fault_id} (have: {sorted(SCRIPTED)})"
        )
    if fault_id == "E13":
        severity = 1.0  # the paper's E13 replays every round; its N is the number of attackers
    return SCRIPTED[fault_id](float(severity), seed)
