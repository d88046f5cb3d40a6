"""Report-content validation: what a report may contain before consensus and fusion see it.

A participant that signs a report holds its keys and can sign anything: NaN, a covariance of
1e300, a negative one, thousands of tracks. Each of these crashed or stalled a round. Every
report is checked here first (by the protocol for signed reports, by the defense for the
unauthenticated wire); a violation rejects the sender with a reason naming the field.

Bounds (``ReportLimits``, documented defaults):
- every float finite; a bounded number of tracks (``max_tracks``, default 64: the scene holds at
  most ``max_vehicles`` = 12 by default, and an attacker's ghosts need not be unbounded);
- covariances (tracks and pose) symmetric positive definite, with standard deviations within
  ``std_factor`` (default 100) of the registered sensors' physical range: from the smallest
  offset (b_d, b_r) divided by it, to the largest error at the sensor's range
  (b + x * range_m) times it; no registered sensor: 0.05 m .. 5 m before the factor;
- positions (tracks and own pose) within ``extent_m`` (default 1000 m) of the scene centre;
  speeds within ``max_speed_mps`` (default 100 m/s), box sizes in [0, ``max_size_m``] (30 m),
  confidences in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from conclave_env.errors import ConfigError
from conclave_env.participants import ParticipantInfo
from conclave_env.report import SensingReport

DEFAULT_SIGMA_M = (0.05, 5.0)  # (smallest, largest) std when no sensor is registered


@dataclass(frozen=True)
class ReportLimits:
    """What a report may contain (see the module docstring for the defaults' reasons)."""

    max_tracks: int = 64
    extent_m: float = 1000.0
    center: tuple[float, float] = (0.0, 0.0)
    max_speed_mps: float = 100.0
    max_size_m: float = 30.0
    std_factor: float = 100.0

    def __post_init__(self) -> None:
        if not isinstance(self.max_tracks, int) or isinstance(self.max_tracks, bool):
            raise ConfigError("limits.max_tracks", f"must be an integer, got {self.max_tracks!r}")
        if not 0 <= self.max_tracks <= 4096:
            raise ConfigError("limits.max_tracks", f"must be in 0..4096, got {self.max_tracks}")
        for name in ("extent_m", "max_speed_mps", "max_size_m", "std_factor"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"limits.{name}", f"must be finite and > 0, got {v!r}")
        if self.std_factor < 1:
            raise ConfigError("limits.std_factor", f"must be >= 1, got {self.std_factor}")


def sensor_sigma_range(info: ParticipantInfo) -> tuple[float, float]:
    """(smallest, largest) position std the participant's registered sensors can produce."""
    if not info.sensors:
        return DEFAULT_SIGMA_M
    lo = min(min(s.b_d, s.b_r) for s in info.sensors)
    hi = max(max(s.b_d + s.x_d * s.range_m, s.b_r + s.x_r * s.range_m) for s in info.sensors)
    return float(lo), float(hi)


def _cov_problem(cov: np.ndarray, lo: float, hi: float) -> str | None:
    """Why the (k, 2, 2) covariances are not symmetric PD with eigenvalues in [lo, hi]."""
    if cov.size == 0:
        return None
    if (np.abs(cov) > hi).any():  # |entries| <= the largest eigenvalue of a PD matrix
        return f"variance outside the sensors' physical range [{lo:.3g}, {hi:.3g}] m^2"
    a, b, c, d = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 0], cov[:, 1, 1]
    scale = np.maximum(np.abs(a), np.abs(d))
    if (np.abs(b - c) > 1e-9 * scale + 1e-300).any():
        return "not symmetric"
    half_tr = 0.5 * (a + d)
    disc = np.sqrt(0.25 * (a - d) ** 2 + b * b)
    small, large = half_tr - disc, half_tr + disc
    if not (small > 0).all():
        return "not positive definite"
    if (small < lo).any() or (large > hi).any():
        return f"variance outside the sensors' physical range [{lo:.3g}, {hi:.3g}] m^2"
    return None


class ReportValidator:
    """Checks reports against the registered participants' sensors and the scene's extent."""

    def __init__(
        self, participants: tuple[ParticipantInfo, ...], limits: ReportLimits | None = None
    ) -> None:
        if limits is not None and not isinstance(limits, ReportLimits):
            raise ConfigError("limits", "must be a ReportLimits")
        self.limits = limits or ReportLimits()
        f = self.limits.std_factor
        self._var: dict[str, tuple[float, float]] = {}
        for p in participants:
            lo, hi = sensor_sigma_range(p)
            self._var[p.name] = ((lo / f) ** 2, (hi * f) ** 2)
        self._center = np.asarray(self.limits.center, float)

    def problem(self, report: SensingReport) -> str | None:
        """None if ``report`` is acceptable, else ``"field: why"``. Never raises."""
        try:
            return self._problem(report)
        except (TypeError, ValueError, AttributeError, IndexError) as exc:
            return f"report: unreadable ({type(exc).__name__})"

    def _problem(self, r: SensingReport) -> str | None:
        lim = self.limits
        t = r.tracks
        k = len(t.position)
        if k > lim.max_tracks:
            return f"tracks: {k} tracks over the limit of {lim.max_tracks}"
        shapes = {
            "pose": (r.pose, (3,)),
            "pose_cov": (r.pose_cov, (2, 2)),
            "tracks.position": (t.position, (k, 2)),
            "tracks.covariance": (t.covariance, (k, 2, 2)),
            "tracks.velocity": (t.velocity, (k, 2)),
            "tracks.size": (t.size, (k, 2)),
            "tracks.heading": (t.heading, (k,)),
            "tracks.confidence": (t.confidence, (k,)),
        }
        for name, (arr, shape) in shapes.items():
            arr = np.asarray(arr)
            if arr.shape != shape:
                return f"{name}: shape {arr.shape}, expected {shape}"
            if not np.isfinite(arr).all():
                return f"{name}: not finite"
        for name in ("time", "speed"):
            if not math.isfinite(float(getattr(r, name))):
                return f"{name}: not finite"
        if abs(float(r.speed)) > lim.max_speed_mps:
            return f"speed: {float(r.speed):.3g} m/s over {lim.max_speed_mps} m/s"
        lo, hi = self._var.get(r.sender, (0.0, 0.0))
        if hi == 0.0:
            return f"sender: {r.sender!r} is not a registered participant"
        why = _cov_problem(np.asarray(r.pose_cov, float)[None], 1e-12, hi)
        if why:
            return f"pose_cov: {why}"
        why = _cov_problem(np.asarray(t.covariance, float), lo, hi)
        if why:
            return f"tracks.covariance: {why}"
        ext2 = lim.extent_m**2
        if float(((np.asarray(r.pose[:2], float) - self._center) ** 2).sum()) > ext2:
            return f"pose: outside the scene ({lim.extent_m} m from its centre)"
        if k:
            if (((t.position - self._center) ** 2).sum(axis=1) > ext2).any():
                return f"tracks.position: outside the scene ({lim.extent_m} m from its centre)"
            if ((t.velocity**2).sum(axis=1) > lim.max_speed_mps**2).any():
                return f"tracks.velocity: over {lim.max_speed_mps} m/s"
            if (t.size < 0).any() or (t.size > lim.max_size_m).any():
                return f"tracks.size: outside [0, {lim.max_size_m}] m"
            if (t.confidence < 0).any() or (t.confidence > 1).any():
                return "tracks.confidence: outside [0, 1]"
        return None
