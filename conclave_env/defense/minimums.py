"""Minimum accuracy requirements (paper 3.4, ``enforceMinimums``).

From the public registry, per participant: its sensors must reach a minimum range and FOV, and
no report may claim to be more accurate than its registered models allow. The floor of a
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
    m = inv2(floor) @ a
    tr = m[..., 0, 0] + m[..., 1, 1]
    det = m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]
    return 0.5 * (tr - np.sqrt(np.maximum(tr * tr - 4 * det, 0.0)))


class AccuracyFloor:
    """Checks reports against the registered minimum accuracy."""

    def __init__(
        self,
        participants: tuple[ParticipantInfo, ...],
        localization: Mapping[str, LocalizationModel] | None = None,
        round_s: float = 1.0,
        tolerance: float = 0.9,
        min_range_m: float = 10.0,
        min_fov_deg: float = 60.0,
    ) -> None:
        self.layout = SensorLayout.of(participants)
        loc = dict(DEFAULT_LOCALIZATION if localization is None else localization)
        models = [loc[p.kind] for p in participants]
        self.loc = np.array([[m.b_long, m.x_long, m.b_lat, m.x_lat] for m in models])
        self.frames = np.maximum(1.0, self.layout.rate_hz * round_s)
        self.round_s = round_s
        self.tolerance = tolerance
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

    def violations(self, meas: Measurements) -> np.ndarray:
        """(P,) participants whose report claims better accuracy than the floors (or registry)."""
        n_p = meas.present.shape[0]
        bad = ~self.registry_ok & meas.present
        loc_floor = self.localization_floor(meas)
        bad |= meas.present & (min_generalized_eig(meas.pose_cov, loc_floor) < self.tolerance)
        # the requirement holds within the registered range (tracks beyond it are not checked)
        tracks = ~meas.is_pose
        if tracks.any():
            dist = self.track_distance(meas)
            tracks &= dist <= self.max_range[meas.reporter]
        if tracks.any():
            sub = np.flatnonzero(tracks)
            floor = self.track_floor(meas, loc_floor, sub, dist[sub])
            low = min_generalized_eig(meas.R[sub], floor) < self.tolerance
            bad |= np.bincount(meas.reporter[sub][low], minlength=n_p) > 0
        return bad
