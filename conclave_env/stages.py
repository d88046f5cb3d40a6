"""Stage hooks: where a fault or an attack attaches to the round's pipeline, and the fault registry.

A fault is one transformation, attached to one stage, for one or several target participants,
with a severity and a start time (simulated seconds). The pipeline calls the hook of its stage
for every active fault; nothing downstream knows who is faulty. The default hooks are identities,
so a subclass overrides only the hook of its own stage.

A fault class registers itself with a class keyword and declares its catalogue row as class
attributes (``attacks.catalogue()`` lists the registrations)::

    @dataclass
    class Blinding(Fault, fault_id="E15"):
        name = "camera blinding"
        stage = Stage.SENSE
        fault_class = "sensor_extrinsics"
        unit = "%"
        severity_range = (0.0, 100.0)
        steps = (10.0, 50.0, 100.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, ClassVar

import numpy as np

from conclave_env.errors import ConfigError
from conclave_env.registry import FAULT_GROUP, Registry
from conclave_env.report import SensingReport


class Stage(StrEnum):
    """The pipeline stages (README.md, Concepts), in data-flow order."""

    SENSE = "sense"
    LOCALIZE = "localize"
    LOCAL_FUSION = "local_fusion"
    REPORT = "report"
    TRANSMIT = "transmit"


@dataclass(frozen=True)
class FaultEntry:
    """One catalogue row: what a registered fault declares about itself."""

    fault_id: str
    name: str
    stage: str
    fault_class: str
    unit: str
    severity_range: tuple[float, float]
    #: the paper protocol's severity steps (10 per fault for E1-E9, 4 for E10-E14)
    steps: tuple[float, ...]
    #: communication faults of the paper vary how many participants are affected ("N vehicles
    #: in the simulation"): the severity of E10-E14 is that number (targets cav_0..cav_{N-1} by
    #: default; a campaign takes the first N of its run's target order)
    severity_is_count: bool = False


#: the fault classes of the paper (Table 1); campaign summaries and reports go by them
FAULT_CLASSES = ("sensor_extrinsics", "injection_removal", "software", "communication")

#: every registered fault class by id (``class X(Fault, fault_id="E15")`` registers X)
FAULTS: Registry[type[Fault]] = Registry("fault", FAULT_GROUP, "fault_id")


@dataclass
class Fault:
    """Base class of faults and attacks. Subclasses set ``stage`` and override one hook.

    A subclass given ``fault_id="E.."`` as a class keyword is registered under that id; it must
    then declare ``name``, ``fault_class``, ``unit``, ``severity_range`` and ``steps`` (and
    ``severity_is_count`` if the catalogue severity is a number of participants).
    """

    fault_id: str
    target: tuple[str, ...]
    severity: float
    start: float
    stage = Stage.REPORT
    name: ClassVar[str] = ""
    fault_class: ClassVar[str] = ""
    unit: ClassVar[str] = ""
    severity_range: ClassVar[tuple[float, float]] = (0.0, 1.0)
    steps: ClassVar[tuple[float, ...]] = ()
    severity_is_count: ClassVar[bool] = False
    #: the id the class registered under (set by the ``fault_id`` class keyword)
    registered_id: ClassVar[str] = ""

    def __init_subclass__(cls, fault_id: str | None = None, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if fault_id is not None:
            cls.registered_id = fault_id
            _check_declaration(cls, fault_id)
            FAULTS.register(fault_id, cls)

    @classmethod
    def entry(cls) -> FaultEntry:
        """This registered fault's catalogue row."""
        return FaultEntry(
            cls.registered_id,
            cls.name,
            str(cls.stage),
            cls.fault_class,
            cls.unit,
            (float(cls.severity_range[0]), float(cls.severity_range[1])),
            tuple(cls.steps),
            bool(cls.severity_is_count),
        )

    @classmethod
    def reading(cls, options: dict[str, Any]) -> FaultEntry:
        """The catalogue row under the fault's ``options`` (``attacks.make``, campaigns).

        ``entry()``, except for a fault whose options change what its severity N means (E14's
        ``n="metres"``): the row's unit, range, steps and ``severity_is_count`` are then those
        of that reading. Campaigns and ``attacks.make`` validate N and turn it into targets by
        this row, so every fault takes the same path. ConfigError names a bad option.
        """
        return cls.entry()

    @classmethod
    def severity_argument(cls, severity: float, options: dict[str, Any]) -> float:
        """The fault's own ``severity`` for catalogue severity ``severity`` (``attacks.make``).

        The identity, except where the catalogue's scale differs from the fault's: a fault whose
        catalogue severity is a participant count may take its own severity from ``options``.
        """
        return severity

    def active(self, agent: str, time: float) -> bool:
        """Whether the fault acts on ``agent`` at simulated time ``time``."""
        return agent in self.target and time >= self.start

    # --- sense: extra yaw (radians) of one sensor's extrinsics -------------------------------
    def sensor_yaw_offset(self, agent: str, sensor_kind: str) -> float:
        return 0.0

    # --- localize: factor on the true localization error's standard deviation ---------------
    def localization_scale(self, agent: str) -> float:
        return 1.0

    # --- local fusion: factor on the covariance a sensor's detections are fused with --------
    def fusion_covariance_scale(self, agent: str, sensor_kind: str) -> float:
        return 1.0

    # --- local fusion: probability that each detection of each object is dropped ------------
    def detection_drop_probability(
        self,
        agent: str,
        positions: np.ndarray,
        intersection: tuple[np.ndarray, float] | None,
        ids: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray | float:
        """Per object (``positions`` (N, 2)): the chance each of its detections by ``agent``'s
        sensors is dropped before local fusion. ``intersection``: (centre, radius) or None;
        ``ids``: the objects' truth ids (N,), -1 for an object absent at the round's last frame
        (its ``positions`` row is then no position), and ``rng`` the round's generator, for a
        fault that decides per object rather than per detection (E5). Called once per round
        per target."""
        return 0.0

    # --- transmit, on a wire with no authentication (TruPercept, none) ----------------------
    def tamper_unauthenticated(
        self, report: SensingReport, previous: dict[str, SensingReport], round: int
    ) -> SensingReport | None:
        """What the target's report becomes on an unauthenticated wire (None: it never arrives).

        ``previous`` holds every participant's report of the previous round, as sent.
        """
        return report

    # --- report: transform the outgoing report ----------------------------------------------
    def tamper_report(
        self, report: SensingReport, rng: np.random.Generator, context: ReportContext
    ) -> SensingReport:
        return report


@dataclass(frozen=True)
class ReportContext:
    """What a report-stage fault may look at: the scene's geometry, never other reports."""

    intersection_center: np.ndarray  # (2,)
    intersection_radius: float  # metres: "in the intersection" means within this radius
    true_pose: np.ndarray  # (3,) the reporter's true pose (a spoofer knows where it is)


def _check_declaration(cls: type, fault_id: str) -> None:
    """A registered fault declares a complete, consistent catalogue row (errors name the field)."""
    where = f"{cls.__qualname__} ({fault_id})"
    if not isinstance(getattr(cls, "stage", None), Stage):
        raise ConfigError("stage", f"{where}: stage must be a Stage, got {cls.stage!r}")
    for attr in ("name", "fault_class", "unit"):
        if not isinstance(getattr(cls, attr), str) or not getattr(cls, attr):
            raise ConfigError(attr, f"{where}: must declare a non-empty {attr}")
    if cls.fault_class not in FAULT_CLASSES:
        raise ConfigError(
            "fault_class", f"{where}: one of {', '.join(FAULT_CLASSES)}, got {cls.fault_class!r}"
        )
    lo, hi = (float(x) for x in cls.severity_range)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ConfigError("severity_range", f"{where}: not a finite (lo, hi), {cls.severity_range}")
    steps = tuple(cls.steps)
    if not steps or not all(lo <= float(s) <= hi for s in steps):
        raise ConfigError("steps", f"{where}: severity steps must be inside {lo:g}..{hi:g}")
