"""Perception faults of the CONClave paper (Table 1): E1-E9 and E14, as stage hooks.

Each fault is a ``conclave_env.stages.Fault`` for one stage: it overrides that stage's hook and
nothing else, acts only on its targets, and leaves every other field untouched. Severity units:
degrees (E1-E3), probability (E4-E6), percent (E7-E9), metres (E14). Randomness comes from the
generator the report stage passes in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np

from conclave_env.config import FRONT_CAMERA, LIDAR, LocalizationModel
from conclave_env.participants import SensorSpec
from conclave_env.report import SensingReport, TrackSet
from conclave_env.sensing.covariance import inv2, oriented_covariance
from conclave_env.sensing.visibility import wrap
from conclave_env.stages import FAULTS, Fault, ReportContext, Stage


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
        self, agent: str, positions: np.ndarray, intersection: tuple[np.ndarray, float] | None
    ) -> np.ndarray | float:
        if not self._mine(agent):
            return 0.0
        return np.where(self.eligible(positions, intersection), float(self.severity), 0.0)


@dataclass
class MaliciousRemoval(RandomDataLoss, fault_id="E5"):
    """E5: with probability N, each detection of a vehicle crossing the intersection removed
    before local fusion."""

    steps: ClassVar[tuple[float, ...]] = _steps(0.1, 1.0, 10)

    name: ClassVar[str] = "malicious removal"

    def eligible(
        self, positions: np.ndarray, intersection: tuple[np.ndarray, float] | None
    ) -> np.ndarray:
        """Only vehicles crossing the intersection."""
        if intersection is None:
            return np.zeros(len(positions), dtype=bool)
        center, radius = intersection
        return np.hypot(*(positions - np.asarray(center)).T) <= radius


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
@dataclass
class SpoofedLocation(PerceptionFault, fault_id="E14"):
    """E14: the participant sends the wrong location for itself (the paper's Table 1): its
    reported pose N metres off, in a direction drawn at fault start; its tracks as sensed.

    ``shift_tracks=True`` is the variant of a consistent spoofer that also shifts its tracks by
    the same vector (as when the spoofed location is the one its sensing is placed with).
    """

    steps: ClassVar[tuple[float, ...]] = (1.0, 2.0, 5.0, 10.0)

    name: ClassVar[str] = "spoofed localization"
    unit: ClassVar[str] = "m"
    severity_range: ClassVar[tuple[float, float]] = (0.0, 50.0)
    fault_class: ClassVar[str] = "communication"
    direction: float | None = field(default=None, compare=False)
    shift_tracks: bool = False

    def tamper_report(
        self, report: SensingReport, rng: np.random.Generator, context: ReportContext
    ) -> SensingReport:
        if not self._mine(report.sender):
            return report
        if self.direction is None:
            self.direction = float(rng.uniform(-np.pi, np.pi))
        shift = self.severity * np.array([math.cos(self.direction), math.sin(self.direction)])
        pose = report.pose.copy()
        pose[0:2] += shift
        if not self.shift_tracks:
            return replace(report, pose=pose)
        t = report.tracks
        return replace(report, pose=pose, tracks=replace(t, position=t.position + shift))


#: this module's registered faults by id (derived from the registrations, not a second list)
PERCEPTION_FAULTS: dict[str, type[PerceptionFault]] = {
    fid: cls for fid, cls in FAULTS.items() if cls.__module__ == __name__
}
