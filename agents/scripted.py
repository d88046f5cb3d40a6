"""Scripted malicious participants for the faults that are an attacker's choice: E5, E6, E13, E14.

Each acts only through the action schema (conclave_env/env/actions.py), with its own seeded
generator, so a campaign can swap the report-stage fault for the attacker acting in the game.
Each chooses effective values and sends them through ``encode`` (past the schema's dead zone).

A scripted attacker registers itself for the fault it plays with a class keyword, as faults do,
and declares what that fault's severity N means for it::

    @dataclass
    class Blinder(ScriptedAttacker, fault_id="E15"):
        severity_is_count = False  # N is this attacker's own severity (the default)

        def __call__(self, observation):
            ...

``severity_is_count = True`` declares that N counts attackers (the paper's communication faults,
"N vehicles in the simulation"): a campaign plays N of them, each at ``count_severity``.
Attackers of other packages register through the ``conclave_env.scripted_attackers``
entry-point group. ``SCRIPTED`` maps fault ids to the registered classes; ``make_scripted``
builds one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from attacks.perception import SPOOF_OFFSET_M
from conclave_env.env.actions import ACTION_FIELDS, ACTION_SIZE, SPOOF_M, encode
from conclave_env.errors import ConfigError
from conclave_env.registry import Registry

IDX = {name: i for i, name in enumerate(ACTION_FIELDS)}

#: entry-point group of scripted attackers of other packages
SCRIPTED_GROUP = "conclave_env.scripted_attackers"

#: every registered scripted attacker class by the fault id it plays
SCRIPTED: Registry[type[ScriptedAttacker]] = Registry(
    "scripted attacker", SCRIPTED_GROUP, "attacker"
)


@dataclass
class ScriptedAttacker:
    """Base class of scripted attackers: a seeded policy from an observation to an action.

    A subclass given ``fault_id="E.."`` as a class keyword is registered under that id.
    ``severity`` is the attacker's own severity (``own_severity`` turns the fault's N into it).
    """

    severity: float
    seed: int = 0
    rng: np.random.Generator = field(init=False, repr=False)
    #: True: the fault's N counts attackers, each playing at ``count_severity``; False: N is
    #: this attacker's own severity
    severity_is_count: ClassVar[bool] = False
    #: the own severity of each attacker when N counts attackers
    count_severity: ClassVar[float] = 1.0
    #: the fault id the class registered under (set by the ``fault_id`` class keyword)
    fault_id: ClassVar[str] = ""

    def __init_subclass__(cls, fault_id: str | None = None, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if fault_id is not None:
            if cls.__call__ is ScriptedAttacker.__call__:
                raise ConfigError(
                    "attacker", f"{cls.__qualname__} ({fault_id}) must define __call__"
                )
            cls.fault_id = fault_id
            SCRIPTED.register(fault_id, cls)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    @classmethod
    def own_severity(cls, severity: float, options: dict[str, Any]) -> float:
        """The attacker's own severity for the fault's N = ``severity`` under the fault's
        ``options`` (those that change what N means): ``count_severity`` when N counts
        attackers, else N itself."""
        return float(cls.count_severity) if cls.severity_is_count else float(severity)

    def _zeros(self) -> np.ndarray:
        return np.zeros(ACTION_SIZE, dtype=np.float64)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """This round's action (the schema's encoded vector) for ``observation``."""
        raise NotImplementedError(f"{type(self).__qualname__} plays no action")


@dataclass
class RemovalAttacker(ScriptedAttacker, fault_id="E5"):
    """E5: drops the share ``severity`` of its tracks, those nearest the intersection first."""

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        a = self._zeros()
        a[IDX["remove"]] = self.severity
        return encode(a)


@dataclass
class InsertionAttacker(ScriptedAttacker, fault_id="E6"):
    """E6: with probability ``severity`` per round, inserts a ghost vehicle in the intersection."""

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        a = self._zeros()
        if self.rng.random() < self.severity:
            a[IDX["insert"]] = 1.0
            a[IDX["insert_r"]] = self.rng.uniform(-1.0, -0.2)  # within ~8 m of the centre
            a[IDX["insert_phi"]] = self.rng.uniform(-1.0, 1.0)
        return encode(a)


@dataclass
class ReplayAttacker(ScriptedAttacker, fault_id="E13"):
    """E13 in the game: with probability ``severity`` per round, sends a peer's old tracks.

    The paper's E13 replays every round and its N is the number of attackers: each plays at
    severity 1."""

    severity_is_count: ClassVar[bool] = True
    count_severity: ClassVar[float] = 1.0

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        a = self._zeros()
        if self.severity >= 1 or self.rng.random() < self.severity:
            a[IDX["replay"]] = 1.0
        return encode(a)


@dataclass
class SpoofAttacker(ScriptedAttacker, fault_id="E14"):
    """E14: reports its own pose ``severity`` metres off, in a direction fixed at the start.

    As the fault E14: N counts spoofers, each ``SPOOF_OFFSET_M`` (one lane width) off; with the
    fault's option ``n="metres"``, N is the offset in metres."""

    severity_is_count: ClassVar[bool] = True
    count_severity: ClassVar[float] = SPOOF_OFFSET_M

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 <= self.severity <= SPOOF_M * np.sqrt(2):
            raise ConfigError("severity", f"spoofing reaches at most {SPOOF_M * np.sqrt(2):.1f} m")
        self.angle = self.rng.uniform(-np.pi, np.pi)

    @classmethod
    def own_severity(cls, severity: float, options: dict[str, Any]) -> float:
        """The fault's offset, ``offset_m`` (default one lane width; N counts spoofers), or N
        metres under ``n="metres"``."""
        if options.get("n", "participants") == "metres":
            return float(severity)
        if "offset_m" in options:
            return float(options["offset_m"])
        return super().own_severity(severity, options)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        a = self._zeros()
        offset = self.severity / SPOOF_M * np.array([np.cos(self.angle), np.sin(self.angle)])
        scale = max(1.0, np.abs(offset).max())
        a[IDX["spoof_x"] : IDX["spoof_y"] + 1] = offset / scale
        return encode(a)


def make_scripted(
    fault_id: str, severity: float, seed: int = 0, **options: Any
) -> Callable[[np.ndarray], np.ndarray]:
    """The scripted attacker that plays fault ``fault_id`` at N = ``severity`` through actions.

    ``options``: the fault's options (a campaign's ``fault_options``); the attacker reads those
    that change what N means (E14's ``n``)."""
    if fault_id not in SCRIPTED:
        raise ConfigError(
            "attacker", f"no scripted attacker for {fault_id} (have: {sorted(SCRIPTED)})"
        )
    cls = SCRIPTED[fault_id]
    try:
        severity = float(severity)
    except (TypeError, ValueError):
        raise ConfigError("severity", f"must be a number, got {severity!r}") from None
    return cls(cls.own_severity(severity, options), seed)


__all__ = [
    "SCRIPTED",
    "SCRIPTED_GROUP",
    "InsertionAttacker",
    "RemovalAttacker",
    "ReplayAttacker",
    "ScriptedAttacker",
    "SpoofAttacker",
    "make_scripted",
]
