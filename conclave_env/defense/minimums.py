"""Minimum accuracy requirements (paper 3.4, ``enforceMinimums``).

From the public registry, per participant: its sensors must reach a minimum range and FOV, and
its reported error may not be larger than its registered sensors give (the paper's rule: "a
possible attack vector would be to report its sensors as incredibly inaccurate"). The *ceiling*
of a reported track's covariance is one frame of its least accurate registered sensor whose
range reaches the track, at the farthest the object can have been during the round, plus the
localization model at the reported speed; the ceiling of a pose covariance is the localization
model. A track the local filter coasted through a missed frame may honestly exceed its ceiling
(the prediction adds velocity uncertainty), so the test is on the report as a whole: a report
with at least ``ceiling_min_tracks`` checked tracks whose every track has its largest
generalized eigenvalue of (reported, ceiling) above ``ceiling_tolerance`` (or whose pose's is
above it) violates the minimums; an inflater inflates every track.

A *floor* is a documented addition (the paper names no rule against claiming too much
accuracy): no report may claim to be more accurate than its registered models allow. The floor of a
reported track's covariance is the best one round of every registered sensor could give at that
distance and bearing (information sum of ``rate_hz x round_s`` frames of each sensor's
parameterized covariance, as if the object stood still at the closest it can have been during the
round given its reported velocity and the reporter's speed) plus the localization model's
covariance at the reported speed; the floor of a pose covariance is the localization model.
The requirement applies within the registered range: tracks farther are not checked. A report
violates the minimums when, in some direction, its variance is below ``tolerance`` x the floor's
(smallest generalized eigenvalue of (reported, floor) below ``tolerance``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from conclave_env import kernels as kernel_choice
from conclave_env.config import CIS_LOCALIZATION, LocalizationModel
from conclave_env.defense.base import ParticipantInfo
from conclave_env.defense.measurements import Measurements
from conclave_env.defense.observability import SensorLayout
from conclave_env.sensing.covariance import inv2, oriented_covariance

DEFAULT_LOCALIZATION: dict[str, LocalizationModel] = {
    "cav": LocalizationModel(),
    "cis": CIS_LOCALIZATION,
}


def min_generalized_eig(a: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of floor^-1 a for stacks of 2x2 SPD matrices."""
    return _generalized_eigs(a, floor)[0]


def max_generalized_eig(a: np.ndarray, ceiling: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of ceiling^-1 a for stacks of 2x2 SPD matrices."""
    return _generalized_eigs(a, ceiling)[1]


def _generalized_eigs(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = inv2(b) @ a
    tr = m[..., 0, 0] + m[..., 1, 1]
    det = m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]
    root = np.sqrt(np.maximum(tr * tr - 4 * det, 0.0))
    return 0.5 * (tr - root), 0.5 * (tr + root)


#: why a participant violates the minimums (``AccuracyFloor.check``)
OK, REGISTRY, ABOVE_CEILING, BELOW_FLOOR = 0, 1, 2, 3
REASONS = {
    REGISTRY: "minimum-range-fov",
    ABOVE_CEILING: "above-registered-error",
    BELOW_FLOOR: "below-minimum-accuracy",
}


class AccuracyFloor:
    """Checks reports against the registered minimum accuracy."""

    #: "compiled": ``check`` runs the compiled kernel (conclave_env/kernels), else this numpy
    kernels = "reference"

    def __init__(
        self,
        participants: tuple[ParticipantInfo, ...],
        localization: Mapping[str, LocalizationModel] | None = None,
        round_s: float = 1.0,
        tolerance: float = 0.9,
        min_range_m: float = 10.0,
        min_fov_deg: float = 60.0,
        ceiling_tolerance: float = 2.0,
        floor: bool = True,
        ceiling_min_tracks: int = 3,
    ) -> None:
        self.layout = SensorLayout.of(participants)
        loc = dict(DEFAULT_LOCALIZATION if localization is None else localization)
        models = [loc[p.kind] for p in participants]
        self.loc = np.array([[m.b_long, m.x_long, m.b_lat, m.x_lat] for m in models])
        self.frames = np.maximum(1.0, self.layout.rate_hz * round_s)
        self.round_s = round_s
        self.tolerance = tolerance
        self.ceiling_tolerance = ceiling_tolerance
        self.ceiling_min_tracks = ceiling_min_tracks
        self.use_floor = floor
        n = len(participants)
        max_range = np.zeros(n)
        np.maximum.at(max_range, self.layout.owner, self.layout.range_m)
        max_fov = np.zeros(n)
        np.maximum.at(max_fov, self.layout.owner, np.degrees(self.layout.fov))
        #: participants whose registered sensors miss the minimum range or FOV: out for good
        self.registry_ok = (max_range >= min_range_m) & (max_fov >= min_fov_deg)
        self.max_range = max_range

    def localization_floor(self, meas: Measurements) -> np.ndarray:
        """(P, 2, 2) localization covariance of the model at each reported speed and heading."""
        b_long, x_long, b_lat, x_lat = self.loc.T
        v = np.abs(meas.speed)
        heading = np.where(meas.present, meas.pose[:, 2], 0.0)
        return oriented_covariance(b_long + x_long * v, b_lat + x_lat * v, heading)

    def track_distance(self, meas: Measurements) -> np.ndarray:
        """(M,) the closest the track can have been to its reporter during the round."""
        rel = meas.z - meas.pose[meas.reporter, 0:2]
        closing = np.hypot(*meas.velocity.T) + np.abs(meas.speed[meas.reporter])
        return np.maximum(np.hypot(rel[:, 0], rel[:, 1]) - closing * self.round_s, 0.0)

    def track_floor(
        self,
        meas: Measurements,
        loc_floor: np.ndarray,
        rows: np.ndarray | None = None,
        distance: np.ndarray | None = None,
    ) -> np.ndarray:
        """(M, 2, 2) best covariance the reporter's registered sensors allow for each track.

        With ``rows``, only those measurements (their ``distance``, if given, as from
        ``track_distance``): the same values as ``track_floor(meas, loc_floor)[rows]``.
        """
        lay = self.layout
        rows = np.arange(len(meas)) if rows is None else rows
        rep = meas.reporter[rows]
        s_of_m = lay.owner[None, :] == rep[:, None]  # (M, S)
        pose = meas.pose[rep]  # (M, 3), reporters are present
        rel = meas.z[rows, None, :] - pose[:, None, 0:2]
        d = (self.track_distance(meas)[rows] if distance is None else distance)[:, None]
        theta = np.arctan2(rel[..., 1], rel[..., 0])
        # the inverse of R(t) diag(a^2, c^2) R(t)^T is R(t) diag(1/a^2, 1/c^2) R(t)^T
        info1 = oriented_covariance(1 / (lay.b_d + lay.x_d * d), 1 / (lay.b_r + lay.x_r * d), theta)
        info = (info1 * (self.frames * s_of_m)[..., None, None]).sum(1)
        return inv2(info) + loc_floor[rep]

    def track_ceiling(self, meas: Measurements, rows: np.ndarray, loc: np.ndarray) -> np.ndarray:
        """(K, 2, 2) one frame of the least accurate registered sensor reaching each track, at
        the farthest the track can have been during the round, plus the localization model;
        NaN where no registered sensor reaches it."""
        lay = self.layout
        rep = meas.reporter[rows]
        rel = meas.z[rows] - meas.pose[rep, 0:2]
        closing = np.hypot(*meas.velocity[rows].T) + np.abs(meas.speed[rep])
        now = np.hypot(rel[:, 0], rel[:, 1])
        d = (now + closing * self.round_s)[:, None]
        theta = np.arctan2(rel[:, 1], rel[:, 0])[:, None]
        cov = oriented_covariance(lay.b_d + lay.x_d * d, lay.b_r + lay.x_r * d, theta)  # (K, S)
        reach = (lay.owner[None, :] == rep[:, None]) & (lay.range_m[None, :] >= now[:, None])
        size = np.where(reach, cov[..., 0, 0] + cov[..., 1, 1], -np.inf)
        worst = np.argmax(size, axis=1)
        out = cov[np.arange(rows.size), worst] + loc[rep]
        out[~reach.any(1)] = np.nan
        return out

    def violations(self, meas: Measurements) -> np.ndarray:
        """(P,) participants whose report breaks the minimums (registry, ceiling or floor)."""
        return self.check(meas) != OK

    def check(self, meas: Measurements) -> np.ndarray:
        """(P,) why each participant violates the minimums: ``OK``, ``REGISTRY``,
        ``ABOVE_CEILING`` (the paper's rule) or ``BELOW_FLOOR`` (the addition)."""
        kern = kernel_choice.kernels() if self.kernels == "compiled" else None
        if kern is not None:
            return self._check_compiled(kern, meas)
        n_p = meas.present.shape[0]
        why = np.full(n_p, OK)
        loc_floor = self.round_localization_floor(meas)
        pose_low, pose_high = _generalized_eigs(meas.pose_cov, loc_floor)
        # ceiling: the pose, and every checked track of the report (its smallest ratio)
        high = meas.present & (pose_high > self.ceiling_tolerance)
        checked = ~meas.is_pose
        if checked.any():
            sub = checked.nonzero()[0]
            ceil = self.track_ceiling(meas, sub, loc_floor)
            ok = np.isfinite(ceil[:, 0, 0])
            sub, ceil = sub[ok], ceil[ok]
            ratio = max_generalized_eig(meas.R[sub], ceil)
            rep = meas.reporter[sub]
            # per reporter with enough checked tracks: its smallest ratio (min is exact)
            least = np.full(n_p, np.inf)
            np.minimum.at(least, rep, ratio)
            enough = np.bincount(rep, minlength=n_p) >= self.ceiling_min_tracks
            high |= enough & (least > self.ceiling_tolerance)
        why[high] = ABOVE_CEILING
        if self.use_floor:
            why[self._below_floor(meas, pose_low) & (why == OK)] = BELOW_FLOOR
        why[~self.registry_ok & meas.present] = REGISTRY
        why[~meas.present] = OK
        return why

    def _check_compiled(self, kern, meas: Measurements) -> np.ndarray:
        """``check`` by the compiled kernel, which also gives the round's floors (cached)."""
        lay = self.layout
        c = np.ascontiguousarray
        why, loc_floor, track_floor = kern.minimums(
            c(meas.z, dtype=float),
            c(meas.R, dtype=float),
            c(meas.reporter, dtype=np.int64),
            c(meas.is_pose, dtype=bool),
            c(meas.velocity, dtype=float),
            c(meas.speed, dtype=float),
            c(meas.pose, dtype=float),
            c(meas.present, dtype=bool),
            c(meas.pose_cov, dtype=float),
            c(lay.owner, dtype=np.int64),
            c(lay.b_d, dtype=float),
            c(lay.x_d, dtype=float),
            c(lay.b_r, dtype=float),
            c(lay.x_r, dtype=float),
            c(lay.range_m, dtype=float),
            c(self.frames, dtype=float),
            c(self.loc, dtype=float),
            c(self.registry_ok, dtype=bool),
            c(self.max_range, dtype=float),
            float(self.round_s),
            float(self.tolerance),
            float(self.ceiling_tolerance),
            int(self.ceiling_min_tracks),
            bool(self.use_floor),
        )
        r = self._round(meas)
        r.setdefault("loc", loc_floor)
        r.setdefault("floor", track_floor)
        return why

    def _round(self, meas: Measurements) -> dict:
        """This round's derived arrays, computed once per measurements object (keyed by its
        identity, which the cache keeps alive)."""
        cache = getattr(self, "_round_cache", None)
        if cache is None or cache[0] is not meas:
            cache = self._round_cache = (meas, {})
        return cache[1]

    def round_localization_floor(self, meas: Measurements) -> np.ndarray:
        """``localization_floor(meas)``, computed once per round's measurements."""
        r = self._round(meas)
        if "loc" not in r:
            r["loc"] = self.localization_floor(meas)
        return r["loc"]

    def round_track_floor(self, meas: Measurements) -> np.ndarray:
        """``track_floor(meas, localization_floor(meas))`` of every row, once per round. Any
        rows of it equal ``track_floor(..., rows)``: the arithmetic is per row (elementwise,
        and a sum over each row's own sensors in sensor order)."""
        r = self._round(meas)
        if "floor" not in r:
            r["floor"] = self.track_floor(meas, self.round_localization_floor(meas))
        return r["floor"]

    def _below_floor(self, meas: Measurements, pose_low: np.ndarray) -> np.ndarray:
        n_p = meas.present.shape[0]
        bad = meas.present & (pose_low < self.tolerance)
        # the requirement holds within the registered range (tracks beyond it are not checked)
        tracks = ~meas.is_pose
        if tracks.any():
            dist = self.track_distance(meas)
            tracks &= dist <= self.max_range[meas.reporter]
        if tracks.any():
            sub = tracks.nonzero()[0]
            floor = self.round_track_floor(meas)[sub]
            low = min_generalized_eig(meas.R[sub], floor) < self.tolerance
            bad |= np.bincount(meas.reporter[sub][low], minlength=n_p) > 0
        return bad
