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
  speeds within ``max_speed_mps`` (default 1000 m/s: no vehicle, but an honest local tracker's
  new track started from clutter or an outlier reaches 234 m/s in 600 fault-free rounds, and a
  100 m/s bound rejected honest CAVs in 13 % of paper-protocol tests), box sizes in
  [0, ``max_size_m``] (30 m), confidences in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from conclave_env.errors import ConfigError
from conclave_env.participants import ParticipantInfo
from conclave_env.report import SensingReport, SharedRounds

DEFAULT_SIGMA_M = (0.05, 5.0)  # (smallest, largest) std when no sensor is registered


@dataclass(frozen=True)
class ReportLimits:
    """What a report may contain (see the module docstring for the defaults' reasons)."""

    max_tracks: int = 64
    extent_m: float = 1000.0
    center: tuple[float, float] = (0.0, 0.0)
    max_speed_mps: float = 1000.0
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
    flat = cov.reshape(-1, 4)
    if float(np.abs(flat).max()) > hi:  # |entries| <= the largest eigenvalue of a PD matrix
        return f"variance outside the sensors' physical range [{lo:.3g}, {hi:.3g}] m^2"
    a, b, c, d = flat.T
    if float(np.abs(b - c).max()) > 1e-9 * float(np.abs(flat).max()):
        return "not symmetric"
    half_tr = 0.5 * (a + d)
    disc = np.sqrt(0.25 * (a - d) ** 2 + b * b)
    small = float((half_tr - disc).min())
    if not small > 0:
        return "not positive definite"
    if small < lo or float((half_tr + disc).max()) > hi:
        return f"variance outside the sensors' physical range [{lo:.3g}, {hi:.3g}] m^2"
    return None


#: verdicts on read-only reports, by the reports' identity and the validator's limits
_CHECKED = SharedRounds()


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
        #: everything a verdict depends on besides the reports (``_CHECKED``'s context)
        self._signature = (self.limits, tuple(sorted(self._var.items())))

    def problems(self, reports: dict[str, SensingReport]) -> dict[str, str]:
        """``{name: problem}`` for the reports that fail; one vectorized pass over all of them
        when every report is well-formed (the common case), else report by report."""
        items = tuple(reports.items())
        # read-only reports (a shared sensing memo's) another copy of the episode validated
        # under the same limits: the same answer
        key = _CHECKED.key(items, self._signature)
        hit = _CHECKED.get(key, items)
        if hit is not None:
            return dict(hit)
        # hostile magnitudes overflow the checks' sums and products to inf or NaN: that is
        # the answer (the report is refused), not a warning (an error under ``-W error``)
        with np.errstate(all="ignore"):
            try:
                fine = self._all_fine(reports)
            except (TypeError, ValueError, AttributeError, IndexError):
                fine = False
            out = {}
            if not fine:
                for name, rep in items:
                    why = self.problem(rep)
                    if why is not None:
                        out[name] = why
        _CHECKED.put(key, items, dict(out))
        return out

    def _all_fine(self, reports: dict[str, SensingReport]) -> bool:
        """True only if every report passes every check of ``problem`` (False: look closer)."""
        lim = self.limits
        if not reports:
            return True
        reps = list(reports.values())
        counts, his, los = [], [], []
        for r in reps:
            t = r.tracks
            k = len(t.position)
            if (
                k > lim.max_tracks
                or r.sender not in self._var
                or type(r.pose) is not np.ndarray
                or r.pose.shape != (3,)
                or type(r.pose_cov) is not np.ndarray
                or r.pose_cov.shape != (2, 2)
                or t.position.shape != (k, 2)
                or t.covariance.shape != (k, 2, 2)
                or t.velocity.shape != (k, 2)
                or t.size.shape != (k, 2)
                or t.heading.shape != (k,)
                or t.confidence.shape != (k,)
                or not abs(float(r.speed)) <= lim.max_speed_mps
                or not math.isfinite(float(r.time))
            ):
                return False
            lo, hi = self._var[r.sender]
            counts.append(k)
            los.append(lo)
            his.append(hi)
        cat = np.concatenate
        pose = cat([r.pose for r in reps]).reshape(-1, 3)
        pos = cat([r.tracks.position for r in reps])
        vel = cat([r.tracks.velocity for r in reps])
        size = cat([r.tracks.size for r in reps])
        conf = cat([r.tracks.confidence for r in reps])
        # pose covariances first, then every track's: one row per 2x2 matrix
        covs = cat(
            (
                cat([r.pose_cov for r in reps]).reshape(-1, 4),
                cat([r.tracks.covariance for r in reps]).reshape(-1, 4),
            )
        )
        heads = cat([r.tracks.heading for r in reps])
        total = pose.sum() + covs.sum() + pos.sum() + vel.sum() + size.sum() + heads.sum()
        if not math.isfinite(float(total + conf.sum())):
            return False
        # per matrix: the bounds of its report's sender (pose: 1e-12 .. the largest)
        his_a = np.array(his)
        lo = cat((np.full(len(reps), 1e-12), np.repeat(los, counts)))
        hi = cat((his_a, np.repeat(his_a, counts)))
        a, b, c, d = covs.T
        mag = np.abs(covs).max(axis=1)
        if not (mag <= hi).all():  # first: bounded entries cannot overflow below
            return False
        half_tr = 0.5 * (a + d)
        disc = np.sqrt(0.25 * (a - d) ** 2 + b * b)
        if not (
            # round-off asymmetry as ``problem`` allows it (1e-9 of the report's largest
            # entry), checked per matrix: at most each report's own allowance
            (np.abs(b - c) <= 1e-9 * mag)
            & (half_tr - disc >= lo)
            & (half_tr + disc <= hi)
            & (half_tr > disc)
        ).all():
            return False
        ext2 = lim.extent_m**2
        where = cat((pose[:, :2], pos)) - self._center  # own positions and tracks'
        if float((where * where).sum(axis=1).max()) > ext2:
            return False
        if len(pos):
            if float((vel * vel).sum(axis=1).max()) > lim.max_speed_mps**2:
                return False
            if float(size.min()) < 0 or float(size.max()) > lim.max_size_m:
                return False
            if float(conf.min()) < 0 or float(conf.max()) > 1:
                return False
        return True

    def problem(self, report: SensingReport) -> str | None:
        """None if ``report`` is acceptable, else ``"field: why"``. Never raises."""
        try:
            with np.errstate(all="ignore"):  # overflow to inf/NaN is refused, not warned of
                return self._problem(report)
        except (TypeError, ValueError, AttributeError, IndexError) as exc:
            return f"report: unreadable ({type(exc).__name__})"

    def _problem(self, r: SensingReport) -> str | None:
        lim = self.limits
        t = r.tracks
        pos, cov, vel, size = t.position, t.covariance, t.velocity, t.size
        k = len(pos)
        if k > lim.max_tracks:
            return f"tracks: {k} tracks over the limit of {lim.max_tracks}"
        fields = (
            ("pose", r.pose, (3,)),
            ("pose_cov", r.pose_cov, (2, 2)),
            ("tracks.position", pos, (k, 2)),
            ("tracks.covariance", cov, (k, 2, 2)),
            ("tracks.velocity", vel, (k, 2)),
            ("tracks.size", size, (k, 2)),
            ("tracks.heading", t.heading, (k,)),
            ("tracks.confidence", t.confidence, (k,)),
        )
        total = float(r.time) + float(r.speed)
        for name, arr, shape in fields:
            if not isinstance(arr, np.ndarray) or arr.shape != shape:
                return f"{name}: shape {np.shape(arr)}, expected {shape}"
            total += float(arr.sum())
        if not math.isfinite(total):  # a NaN or an infinity somewhere (or an overflow): which
            for name in ("time", "speed"):
                if not math.isfinite(float(getattr(r, name))):
                    return f"{name}: not finite"
            for name, arr, _ in fields:
                if not np.isfinite(arr).all():
                    return f"{name}: not finite"
        if abs(float(r.speed)) > lim.max_speed_mps:
            return f"speed: {float(r.speed):.3g} m/s over {lim.max_speed_mps} m/s"
        lo, hi = self._var.get(r.sender, (0.0, 0.0))
        if hi == 0.0:
            return f"sender: {r.sender!r} is not a registered participant"
        why = _cov_problem(np.asarray(r.pose_cov, float)[None], 1e-12, hi)
        if why:
            return f"pose_cov: {why}"
        why = _cov_problem(cov, lo, hi)
        if why:
            return f"tracks.covariance: {why}"
        ext2 = lim.extent_m**2
        c = self._center
        if (r.pose[0] - c[0]) ** 2 + (r.pose[1] - c[1]) ** 2 > ext2:
            return f"pose: outside the scene ({lim.extent_m} m from its centre)"
        if k:
            d = pos - c
            if float((d * d).sum(axis=1).max()) > ext2:
                return f"tracks.position: outside the scene ({lim.extent_m} m from its centre)"
            if float((vel * vel).sum(axis=1).max()) > lim.max_speed_mps**2:
                return f"tracks.velocity: over {lim.max_speed_mps} m/s"
            if float(size.min()) < 0 or float(size.max()) > lim.max_size_m:
                return f"tracks.size: outside [0, {lim.max_size_m}] m"
            conf = t.confidence
            if float(conf.min()) < 0 or float(conf.max()) > 1:
                return "tracks.confidence: outside [0, 1]"
        return None
