"""Who should have seen each fused track: registered FOV and range, modelled occlusion.

The defense knows each participant's registered sensors (``ParticipantInfo``) and its reported
pose; occlusion is the shared ground-plane model of ``conclave_env.sensing.visibility`` with the
fused tracks as boxes. A participant should see a track when one of its sensors covers the
track's centre and the visible fraction from the participant's position is at least the
threshold (0.5). A participant never "should see" its own vehicle.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from conclave_env import kernels as kernel_choice
from conclave_env.defense.base import ParticipantInfo
from conclave_env.sensing.visibility import _CULL_MARGIN, in_fov_and_range, visible_fraction


@dataclass(frozen=True)
class SensorLayout:
    """Every registered sensor of the fleet as arrays."""

    owner: np.ndarray  # (S,) participant index
    fov: np.ndarray  # (S,) radians
    range_m: np.ndarray  # (S,)
    mount: np.ndarray  # (S,) radians
    b_d: np.ndarray
    x_d: np.ndarray
    b_r: np.ndarray
    x_r: np.ndarray
    rate_hz: np.ndarray
    n_participants: int

    @staticmethod
    def of(participants: tuple[ParticipantInfo, ...]) -> SensorLayout:
        """The layout of ``participants``' registered sensors."""
        rows = [(i, s) for i, p in enumerate(participants) for s in p.sensors]
        col = lambda f: np.array([f(s) for _, s in rows], dtype=float)  # noqa: E731
        return SensorLayout(
            owner=np.array([i for i, _ in rows], dtype=int),
            fov=np.radians(col(lambda s: s.fov_deg)),
            range_m=col(lambda s: s.range_m),
            mount=np.radians(col(lambda s: s.mount_yaw_deg)),
            b_d=col(lambda s: s.b_d),
            x_d=col(lambda s: s.x_d),
            b_r=col(lambda s: s.b_r),
            x_r=col(lambda s: s.x_r),
            rate_hz=col(lambda s: s.rate_hz),
            n_participants=len(participants),
        )

    def coverage(self, pose: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, ...]:
        """Per sensor: (covers (S, N), distance (S, N), bearing (S, N)) from the owners' poses."""
        p = pose[self.owner]
        return in_fov_and_range(p[:, 0:2], p[:, 2] + self.mount, self.fov, self.range_m, points)

    def per_participant(self, per_sensor: np.ndarray) -> np.ndarray:
        """OR of a (S, N) boolean array over each participant's sensors -> (P, N)."""
        if self.owner.size == self.n_participants:  # one sensor each
            return per_sensor.copy()
        return np.logical_or.reduceat(per_sensor, self._starts, axis=0)

    @functools.cached_property
    def _starts(self) -> np.ndarray:
        """Each participant's first sensor row (``owner`` is sorted)."""
        return np.searchsorted(self.owner, np.arange(self.n_participants))


def should_see(
    layout: SensorLayout,
    pose: np.ndarray,
    present: np.ndarray,
    center: np.ndarray,
    size: np.ndarray,
    heading: np.ndarray,
    own_track: np.ndarray,
    min_visibility: float = 0.5,
    n_rays: int = 8,
    kernels: str = "reference",
) -> tuple[np.ndarray, np.ndarray]:
    """(should_see (P, T) bool, visible fraction (P, T)) of the tracks' boxes; ``kernels``
    "compiled" computes the visible fraction with the compiled kernel."""
    n_p, n_t = layout.n_participants, center.shape[0]
    if n_t == 0 or not present.any():
        return np.zeros((n_p, n_t), dtype=bool), np.zeros((n_p, n_t))
    safe_pose = np.where(present[:, None], pose, 0.0)
    covers, _, _ = layout.coverage(safe_pose, center)
    covered = layout.per_participant(covers)
    kern = kernel_choice.kernels() if kernels == "compiled" else None
    if kern is not None:
        vis = kern.visible_fraction(
            np.ascontiguousarray(safe_pose[:, 0:2], dtype=float),
            np.ascontiguousarray(center, dtype=float),
            np.ascontiguousarray(size[:, 0], dtype=float),
            np.ascontiguousarray(size[:, 1], dtype=float),
            np.ascontiguousarray(heading, dtype=float),
            np.ones(n_t, dtype=bool),
            np.ascontiguousarray(own_track, dtype=np.int64),
            int(n_rays),
            _CULL_MARGIN,
        )
    else:
        vis = visible_fraction(
            safe_pose[:, 0:2],
            center,
            size[:, 0],
            size[:, 1],
            heading,
            np.ones(n_t, dtype=bool),
            own_track,
            n_rays,
        )
    vis = np.where(present[:, None], vis, 0.0)
    return covered & (vis >= min_visibility), vis
