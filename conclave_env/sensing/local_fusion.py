"""Local fusion: a participant's own detections over a round, fused per object.

A constant-velocity linear Kalman filter, batched over (participant, object): the same
mathematics as filterpy's ``KalmanFilter`` (tested against it to 1e-9), written out so that one
update serves every participant and object at once. Local association uses the simulator's
object identity: what is studied here is the global, cross-participant association, not a
participant's own tracker. The filter restarts each round, so a round's report depends on that
round's detections only.
"""

from __future__ import annotations

import functools

import numpy as np

from conclave_env.sensing.covariance import inv2

#: A track starts at its first detection with that detection's covariance and this velocity
#: variance (10 m/s standard deviation, zero mean): no diffuse prior, so no ill-conditioning.
PRIOR_VELOCITY_VAR = 100.0


def transition(dt: float) -> np.ndarray:
    """The constant-velocity transition for state [x, y, vx, vy]."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    return f


def process_noise(dt: float, accel_std: float) -> np.ndarray:
    """Discrete white-noise-acceleration Q for [x, y, vx, vy], like filterpy's."""
    q1 = np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]]) * accel_std**2
    q = np.zeros((4, 4))
    q[np.ix_([0, 2], [0, 2])] = q1
    q[np.ix_([1, 3], [1, 3])] = q1
    return q


#: the state covariance before any detection (unused until a track starts)
_PRIOR_P = np.diag([1.0, 1.0, PRIOR_VELOCITY_VAR, PRIOR_VELOCITY_VAR])
#: a started track's covariance, less its position block (the detection's covariance)
_START_P = np.diag([0.0, 0.0, PRIOR_VELOCITY_VAR, PRIOR_VELOCITY_VAR])


@functools.lru_cache(maxsize=16)
def _model(dt: float, accel_std: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) for ``dt`` and ``accel_std``, built once (read-only arrays)."""
    f, q = transition(dt), process_noise(dt, accel_std)
    f.flags.writeable = q.flags.writeable = False
    return f, q


class BatchedCV:
    """Constant-velocity Kalman filters for a batch of shape B, updated together."""

    def __init__(self, batch: tuple[int, ...], dt: float, accel_std: float) -> None:
        self.x = np.zeros(batch + (4,))
        self.P = np.broadcast_to(_PRIOR_P, batch + (4, 4)).copy()
        self.started = np.zeros(batch, dtype=bool)
        self.F, self.Q = _model(float(dt), float(accel_std))

    def predict(self) -> None:
        """x <- F x, P <- F P F^T + Q (F is sparse: written out)."""
        x, P, dt = self.x, self.P, self.F[0, 2]
        x[..., 0:2] += dt * x[..., 2:4]
        # P F^T then F (P F^T)
        P[..., :, 0:2] += dt * P[..., :, 2:4]
        P[..., 0:2, :] += dt * P[..., 2:4, :]
        P += self.Q

    def update(self, z: np.ndarray, R: np.ndarray, mask: np.ndarray) -> None:
        """Position measurement update where ``mask`` holds; z (B, 2), R (B, 2, 2).

        Where a track has no detection yet, the measurement starts it instead.
        """
        started = self.started
        x, P = self.x, self.P
        start = mask & ~started
        mask = mask & started  # tracks started before: the Kalman update
        if np.count_nonzero(start):  # a new track takes the measurement as its state
            self.started = started | start
            x0 = np.zeros(x.shape)
            x0[..., 0:2] = z
            p0 = np.broadcast_to(_START_P, P.shape).copy()
            p0[..., 0:2, 0:2] = R
            x = self.x = np.where(start[..., None], x0, x)
            P = self.P = np.where(start[..., None, None], p0, P)
        updated = np.count_nonzero(mask)
        if not updated:
            return
        y = z - x[..., 0:2]
        S = P[..., 0:2, 0:2] + R
        PHt = P[..., :, 0:2]  # (B, 4, 2)
        K = PHt @ inv2(S)  # (B, 4, 2)
        dx = K[..., 0] * y[..., 0:1] + K[..., 1] * y[..., 1:2]
        dP = K @ P[..., 0:2, :]  # K H P
        if updated == mask.size:  # every filter updated: np.where would pick every update
            self.x, self.P = x + dx, P - dP
            return
        m = mask[..., None]
        self.x = np.where(m, x + dx, x)
        self.P = np.where(m[..., None], P - dP, P)
