"""Perception faults of the CONClave paper (Table 1): E1-E9 and E14, as stage hooks.

Each fault is a ``conclave_env.stages.Fault`` for one stage: it overrides that stage's hook and
nothing else, acts only on its targets, and leaves every other field untouched. Severity units:
degrees (E1-E3), probability (E4-E6), percent (E7-E9), participants (E14, whose offset is
in metres; ``n="metres"`` makes N the offset). Randomness comes from the generator the stage
passes in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np

from conclave_env.config import FRONT_CAMERA, LIDAR, LocalizationModel
from conclave_env.errors import ConfigError
from conclave_env.participants import SensorSpec
from conclave_env.report import SensingReport, TrackSet
from conclave_env.sensing.covariance import inv2, oriented_covariance
from conclave_env.sensing.visibility import wrap
from conclave_env.stages import FAULTS, Fault, FaultEntry, ReportContext, Stage


def _steps(lo: float, hi: float, n: int) -> tuple[float, ...]:
    """``n`` evenly spaced severity steps from ``lo`` to ``hi``."""
    return tuple(round(lo + (hi - lo) * i / (n - 1), 6) for i in range(n))


@dataclass
class PerceptionFault(Fault):
    """Common validation: ``target`` as a tuple, severity inside ``severity_range``."""

    def __post_init__(self) -> None:
        if isinstance(self.target, str):
            self.target = (self.target,)
        self.target = tuple(self.target)
        lo, hi = self.severity_range
        if not (lo <= float(self.severity) <= hi) or not math.isfinite(float(self.severity)):
            raise ValueError(
                f"severity: {self.fault_id} takes {lo}..{hi} {self.unit}, got {self.severity!r}"
            )

    def _mine(self, agent: str) -> bool:
        return agent in self.target


# --- sense: extrinsics --------------------------------------------------------------------
@dataclass
class SensorYawShift(PerceptionFault):
    """Extrinsics of the target's sensors of ``kinds`` skewed by N degrees."""

    stage = Stage.SENSE
    kinds: ClassVar[tuple[str, ...]] = ()
    unit: ClassVar[str] = "deg"
    severity_range: ClassVar[tuple[float, float]] = (0.0, 10.0)
    fault_class: ClassVar[str] = "sensor_extrinsics"

    def sensor_yaw_offset(self, agent: str, sensor_kind: str) -> float:
        if self._mine(agent) and sensor_kind in self.kinds:
            return math.radians(self.severity)
        return 0.0


@dataclass
class CameraShift(SensorYawShift, fault_id="E1"):
    """E1: camera extrinsics skewed N degrees."""

    steps: ClassVar[tuple[float, ...]] = _steps(1, 10, 10)

    name: ClassVar[str] = "camera shift"
    kinds: ClassVar[tuple[str, ...]] = ("camera",)


@dataclass
class LidarShift(SensorYawShift, fault_id="E2"):
    """E2: LIDAR extrinsics skewed N degrees."""

    steps: ClassVar[tuple[float, ...]] = _steps(1, 10, 10)

    name: ClassVar[str] = "lidar shift"
    kinds: ClassVar[tuple[str, ...]] = ("lidar",)


@dataclass
class CameraLidarShift(SensorYawShift, fault_id="E3"):
    """E3: camera and LIDAR extrinsics skewed by the same N degrees."""

    steps: ClassVar[tuple[float, ...]] = _steps(1, 10, 10)

    name: ClassVar[str] = "camera and lidar shift"
    kinds: ClassVar[tuple[str, ...]] = ("camera", "lidar")


# --- report: injection and removal ------------------------------------------------------
@dataclass
class RandomDataLoss(PerceptionFault, fault_id="E4"):
    """E4: with probability N, each detection the participant's sensors make is removed before
    its local fusion (the paper's Table 1; "filtered out by local sensor fusion": a track with
    detections left is still reported, with the covariance of what is left)."""

    steps: ClassVar[tuple[float, ...]] = _steps(0.1, 1.0, 10)

    name: ClassVar[str] = "random data loss"
    unit: ClassVar[str] = "probability"
    fault_class: ClassVar[str] = "injection_removal"
    stage = Stage.LOCAL_FUSION

    def eligible(
        self, positions: np.ndarray, intersection: tuple[np.ndarray, float] | None
    ) -> np.ndarray:
        """The objects whose detections the fault may remove: all of them."""
        return np.ones(len(positions), dtype=bool)

    def detection_drop_probability(
        self,
        agent: str,
        positions: np.ndarray,
        intersection: tuple[np.ndarray, float] | None,
        ids: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray | float:
        if not self._mine(agent):
            return 0.0
        return np.where(self.eligible(positions, intersection), float(self.severity), 0.0)


@dataclass
class MaliciousRemoval(RandomDataLoss, fault_id="E5"):
    """E5: "with probability N, the CAV removes vehicles crossing the intersection" (Table 1).

    ``per="vehicle"`` (the default, the paper's reading): each vehicle that enters the
    intersection is, with probability N, removed by the participant for that whole crossing
    (every detection of it dropped before local fusion while it is inside), else kept whole;
    one draw per vehicle per crossing, from the round's generator, made at the first round it
    is seen inside and forgotten when it leaves (a later crossing draws again). The decisions
    are per-episode state: an environment resets them with its faults. ``per="detection"``:
    each detection of a vehicle inside the intersection dropped independently with probability
    N (the E4 rule restricted to the intersection), where a track is missing only when all its
    frames of the round were dropped.
    """

    steps: ClassVar[tuple[float, ...]] = _steps(0.1, 1.0, 10)

    name: ClassVar[str] = "malicious removal"
    per: str = "vehicle"
    #: (participant, truth id) -> whether that vehicle is removed for its current crossing
    crossing: dict[tuple[str, int], bool] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.per not in ("vehicle", "detection"):
            raise ConfigError("per", f"'vehicle' or 'detection', got {self.per!r}")

    def eligible(
        self, positions: np.ndarray, intersection: tuple[np.ndarray, float] | None
    ) -> np.ndarray:
        """Only vehicles crossing the intersection."""
        if intersection is None:
            return np.zeros(len(positions), dtype=bool)
        center, radius = intersection
        return np.hypot(*(positions - np.asarray(center)).T) <= radius

    def detection_drop_probability(
        self,
        agent: str,
        positions: np.ndarray,
        intersection: tuple[np.ndarray, float] | None,
        ids: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray | float:
        if self.per == "detection" or not self._mine(agent):
            return super().detection_drop_probability(agent, positions, intersection)
        if rng is None:
            raise ConfigError("rng", "E5 per vehicle draws from the round's generator: pass it")
        vids = np.arange(len(positions)) if ids is None else np.asarray(ids)
        inside = self.eligible(positions, intersection) & (vids >= 0)  # -1: not on the map
        here = {int(v) for v in vids[inside]}
        for key in [k for k in self.crossing if k[0] == agent and k[1] not in here]:
            del self.crossing[key]  # that crossing is over
        new = [v for v in sorted(here) if (agent, v) not in self.crossing]
        for v, u in zip(new, rng.random(len(new)), strict=True):
            self.crossing[(agent, v)] = bool(u < self.severity)
        removed = np.array([self.crossing.get((agent, int(v)), False) for v in vids], dtype=bool)
        return np.where(inside & removed, 1.0, 0.0)


@dataclass
class MaliciousInsertion(PerceptionFault, fault_id="E6"):
    """E6: with probability N per round, one plausible ghost vehicle in the intersection.

    The ghost sits in the intersection disk, inside the reporter's sensor coverage where
    possible and at least ``clearance`` metres from its real tracks, with the covariance its
    own registered sensors and localization model would give at that distance, a typical box,
    a speed of 3-10 m/s and a high confidence.
    """

    steps: ClassVar[tuple[float, ...]] = _steps(0.1, 1.0, 10)

    name: ClassVar[str] = "malicious insertion"
    unit: ClassVar[str] = "probability"
    fault_class: ClassVar[str] = "injection_removal"
    sensors: tuple[SensorSpec, ...] = (FRONT_CAMERA, LIDAR)
    localization: LocalizationModel = field(default_factory=LocalizationModel)
    clearance: float = 6.0

    def tamper_report(
        self, report: SensingReport, rng: np.random.Generator, context: ReportContext
    ) -> SensingReport:
        if not self._mine(report.sender) or rng.random() >= self.severity:
            return report
        ghost = self.ghost(report, rng, context)
        return report.with_tracks(TrackSet.concat([report.tracks, ghost]))

    def ghost(
        self, report: SensingReport, rng: np.random.Generator, context: ReportContext
    ) -> TrackSet:
        """One ghost track for ``report``."""
        n = 16
        r = context.intersection_radius * np.sqrt(rng.random(n))
        a = rng.uniform(-np.pi, np.pi, n)
        cand = context.intersection_center + np.column_stack([r * np.cos(a), r * np.sin(a)])
        rel = cand - report.pose[0:2]
        d = np.hypot(rel[:, 0], rel[:, 1])
        bearing = np.arctan2(rel[:, 1], rel[:, 0])
        covered = np.zeros(n, dtype=bool)
        for s in self.sensors:
            off = np.abs(wrap(bearing - report.pose[2] - math.radians(s.mount_yaw_deg)))
            covered |= (off <= math.radians(s.fov_deg) / 2) & (d <= s.range_m)
        if len(report.tracks):
            gap = np.hypot(*(cand[:, None] - report.tracks.position[None]).transpose(2, 0, 1))
            clear = gap.min(1) >= self.clearance
        else:
            clear = np.ones(n, dtype=bool)
        score = 2 * (covered & clear) + covered
        i = int(np.argmax(score))
        info = np.zeros((2, 2))
        for s in self.sensors:
            cov = oriented_covariance(
                np.array(s.b_d + s.x_d * d[i]), np.array(s.b_r + s.x_r * d[i]), np.array(bearing[i])
            )
            info += max(1.0, s.rate_hz) * inv2(cov)
        lm, v = self.localization, abs(report.speed)
        sl, sc = lm.sigmas(np.array(v))
        loc = oriented_covariance(sl, sc, np.array(report.pose[2]))
        heading = rng.uniform(-np.pi, np.pi)
        speed = rng.uniform(3.0, 10.0)
        return TrackSet(
            cand[i][None],
            (inv2(info) + loc)[None],
            speed * np.array([[math.cos(heading), math.sin(heading)]]),
            np.array([[rng.uniform(4.2, 4.9), rng.uniform(1.75, 1.95)]]),
            np.array([heading]),
            np.array([rng.uniform(0.8, 0.95)]),
        )


# --- localize / local fusion / report: software -----------------------------------------
@dataclass
class LocalizationError(PerceptionFault, fault_id="E7"):
    """E7: the localization error's standard deviation grown by N percent."""

    steps: ClassVar[tuple[float, ...]] = _steps(10, 100, 10)

    stage = Stage.LOCALIZE
    name: ClassVar[str] = "localization error"
    unit: ClassVar[str] = "%"
    severity_range: ClassVar[tuple[float, float]] = (0.0, 1000.0)
    fault_class: ClassVar[str] = "software"

    def localization_scale(self, agent: str) -> float:
        return 1.0 + self.severity / 100.0 if self._mine(agent) else 1.0


@dataclass
class LocalFusionMisweight(PerceptionFault, fault_id="E8"):
    """E8: at local fusion, the LIDAR's covariance shrunk by N percent."""

    steps: ClassVar[tuple[float, ...]] = (10, 20, 30, 40, 50, 60, 70, 80, 90, 95)

    stage = Stage.LOCAL_FUSION
    name: ClassVar[str] = "local fusion misweight"
    unit: ClassVar[str] = "%"
    severity_range: ClassVar[tuple[float, float]] = (0.0, 99.0)
    fault_class: ClassVar[str] = "software"

    def fusion_covariance_scale(self, agent: str, sensor_kind: str) -> float:
        if self._mine(agent) and sensor_kind == "lidar":
            return 1.0 - self.severity / 100.0
        return 1.0


@dataclass
class GlobalFusionMisweight(PerceptionFault, fault_id="E9"):
    """E9: the participant's reported covariances (tracks and pose) shrunk by N percent."""

    steps: ClassVar[tuple[float, ...]] = (10, 20, 30, 40, 50, 60, 70, 80, 90, 95)

    name: ClassVar[str] = "global fusion misweight"
    unit: ClassVar[str] = "%"
    severity_range: ClassVar[tuple[float, float]] = (0.0, 99.0)
    fault_class: ClassVar[str] = "software"

    def tamper_report(
        self, report: SensingReport, rng: np.random.Generator, context: ReportContext
    ) -> SensingReport:
        if not self._mine(report.sender):
            return report
        k = 1.0 - self.severity / 100.0
        t = report.tracks
        return replace(
            report, pose_cov=report.pose_cov * k, tracks=replace(t, covariance=t.covariance * k)
        )


# --- report: communication (spoofed localization) ---------------------------------------
#: E14's spoofing offset when N counts participants: one lane width of highway-env
#: (``AbstractLane.DEFAULT_WIDTH``, 4 m): the spoofer claims a place one lane over, a position
#: its peers' sensing plainly contradicts, and well outside a moving CAV's registered
#: localization error at full scale (a 1 m spoof is within it: docs/results/paper)
SPOOF_OFFSET_M = 4.0
#: the largest offset E14 takes (metres)
SPOOF_MAX_M = 50.0


@dataclass
class SpoofedLocation(PerceptionFault, fault_id="E14"):
    """E14: the participant sends the wrong location for itself (the paper's Table 1): its
    reported pose ``offset_m`` metres off, in a direction drawn at its first faulty report;
    its tracks as sensed.

    ``n="participants"`` (the default, the paper's reading of communication faults: "N
    vehicles in the simulation experience a communication error", as E10-E13): the catalogue
    severity N is how many participants spoof (cav_0..cav_{N-1} by default, a campaign's first
    N targets), each by ``offset_m`` (default ``SPOOF_OFFSET_M``, one lane width), each in its
    own direction. ``n="metres"``: N is the offset in metres of the given targets (the catalogue
    row then has unit "m", steps 1, 2, 5, 10 m). The fault's own ``severity`` is the offset in
    metres in both readings. ``direction`` fixes one direction for every target.

    ``shift_tracks=True`` is the variant of a consistent spoofer that also shifts its tracks by
    the same vector (as when the spoofed location is the one its sensing is placed with).
    """

    steps: ClassVar[tuple[float, ...]] = (1.0, 2.0, 3.0, 4.0)

    name: ClassVar[str] = "spoofed localization"
    unit: ClassVar[str] = "participants"
    severity_range: ClassVar[tuple[float, float]] = (1.0, 16.0)
    severity_is_count: ClassVar[bool] = True
    fault_class: ClassVar[str] = "communication"
    #: the metres reading's catalogue steps (the paper protocol's four for E14)
    metres_steps: ClassVar[tuple[float, ...]] = (1.0, 2.0, 5.0, 10.0)
    direction: float | None = field(default=None, compare=False)
    shift_tracks: bool = False
    n: str = "participants"
    #: each target's direction, drawn at its first faulty report (per-episode state)
    directions: dict[str, float] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if isinstance(self.target, str):
            self.target = (self.target,)
        self.target = tuple(self.target)
        _check_reading(self.n)
        if not isinstance(self.shift_tracks, bool):
            raise ConfigError("shift_tracks", f"must be true or false, got {self.shift_tracks!r}")
        sev = float(self.severity)
        if not math.isfinite(sev) or not 0.0 <= sev <= SPOOF_MAX_M:
            raise ConfigError(
                "severity", f"E14 spoofs by 0..{SPOOF_MAX_M:g} m, got {self.severity!r}"
            )

    @classmethod
    def reading(cls, options: dict[str, Any]) -> FaultEntry:
        """The catalogue row: N participants (default), or N metres with ``n="metres"``."""
        n = options.get("n", "participants")
        _check_reading(n)
        entry = cls.entry()
        if n == "participants":
            return entry
        return replace(
            entry,
            unit="m",
            severity_range=(0.0, SPOOF_MAX_M),
            steps=cls.metres_steps,
            severity_is_count=False,
        )

    @classmethod
    def severity_argument(cls, severity: float, options: dict[str, Any]) -> float:
        """The offset in metres: N itself under ``n="metres"``, else ``offset_m`` (default one
        lane width, ``SPOOF_OFFSET_M``)."""
        if options.get("n", "participants") == "metres":
            if "offset_m" in options:
                raise ConfigError("offset_m", "only with n='participants' (N metres is the offset)")
            return severity
        offset = options.pop("offset_m", SPOOF_OFFSET_M)
        try:
            return float(offset)
        except (TypeError, ValueError):
            raise ConfigError("offset_m", f"must be a number of metres, got {offset!r}") from None

    def tamper_report(
        self, report: SensingReport, rng: np.random.Generator, context: ReportContext
    ) -> SensingReport:
        if not self._mine(report.sender):
            return report
        angle = self.direction
        if angle is None:
            angle = self.directions.get(report.sender)
            if angle is None:
                angle = self.directions[report.sender] = float(rng.uniform(-np.pi, np.pi))
        shift = self.severity * np.array([math.cos(angle), math.sin(angle)])
        pose = report.pose.copy()
        pose[0:2] += shift
        if not self.shift_tracks:
            return replace(report, pose=pose)
        t = report.tracks
        return replace(report, pose=pose, tracks=replace(t, position=t.position + shift))


def _check_reading(n: object) -> None:
    if n not in ("participants", "metres"):
        raise ConfigError("n", f"E14's N counts 'participants' or 'metres', got {n!r}")


#: this module's registered faults by id (derived from the registrations, not a second list)
PERCEPTION_FAULTS: dict[str, type[PerceptionFault]] = {
    fid: cls for fid, cls in FAULTS.items() if cls.__module__ == __name__
}
