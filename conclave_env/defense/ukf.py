"""Track filters of the global fusion: EKF predict and UKF update, batched over tracks.

State ``[x, y, vx, vy]`` (constant velocity). The motion model is linear, so the EKF predict is
the exact Kalman predict with Jacobian F. The update is an unscented Kalman update with Van der
Merwe's scaled sigma points, the same mathematics as filterpy's ``UnscentedKalmanFilter.update``
(tested against it to 1e-9), written out over a batch so one call serves every
(track, measurement) hypothesis of a round. The benchmark in ``benchmarks/bench_trust.py``
compares it with filterpy (docs/trust.md).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from conclave_env.sensing.covariance import inv2

DIM_X = 4


def transition(dt: float) -> np.ndarray:
    """Constant-velocity transition matrix for ``[x, y, vx, vy]``."""
    f = np.eye(DIM_X)
    f[0, 2] = f[1, 3] = dt
    return f


def process_noise(dt: float, accel_std: float) -> np.ndarray:
    """Discrete white-noise acceleration Q for ``[x, y, vx, vy]``."""
    q1 = np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]]) * accel_std**2
    q = np.zeros((DIM_X, DIM_X))
    q[np.ix_([0, 2], [0, 2])] = q1
    q[np.ix_([1, 3], [1, 3])] = q1
    return q


def ekf_predict(
    x: np.ndarray, P: np.ndarray, dt: float, accel_std: float
) -> tuple[np.ndarray, np.ndarray]:
    """EKF predict of a batch: x (N, 4), P (N, 4, 4) -> (F x, F P F^T + Q)."""
    F, FT, Q = _motion(float(dt), float(accel_std))
    return x @ FT, F @ P @ FT + Q


@functools.lru_cache(maxsize=64)
def _motion(dt: float, accel_std: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F, F^T, Q) for one step (rounds repeat the same dt: built once, read-only)."""
    F = transition(dt)
    Q = process_noise(dt, accel_std)
    F.flags.writeable = Q.flags.writeable = False
    return F, F.T, Q  # F.T a view, as the product always took it


@dataclass(frozen=True)
class MerweWeights:
    """Van der Merwe scaled sigma points (filterpy's ``MerweScaledSigmaPoints``)."""

    n: int = DIM_X
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0

    @property
    def lam(self) -> float:
        return self.alpha**2 * (self.n + self.kappa) - self.n

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """(Wm, Wc), each (2n + 1,)."""
        wm, wc = self._weights
        return wm.copy(), wc.copy()

    @functools.cached_property
    def _weights(self) -> tuple[np.ndarray, np.ndarray]:
        lam, n = self.lam, self.n
        wm = np.full(2 * n + 1, 0.5 / (n + lam))
        wc = wm.copy()
        wm[0] = lam / (n + lam)
        wc[0] = lam / (n + lam) + (1 - self.alpha**2 + self.beta)
        return wm, wc

    def sigma_points(self, x: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Sigma points of a batch: x (N, n), P (N, n, n) -> (N, 2n + 1, n)."""
        L = np.linalg.cholesky((self.n + self.lam) * P)  # lower: rows of U = columns of L
        cols = L.swapaxes(-1, -2)  # (N, n, n): row k = k-th column of L
        return np.concatenate([x[:, None, :], x[:, None, :] + cols, x[:, None, :] - cols], axis=1)


def ukf_update(
    x: np.ndarray,
    P: np.ndarray,
    z: np.ndarray,
    R: np.ndarray,
    points: MerweWeights = MerweWeights(),
) -> tuple[np.ndarray, np.ndarray]:
    """Unscented update with a position measurement, batched.

    x (N, 4), P (N, 4, 4), z (N, 2), R (N, 2, 2) -> posterior (x, P). h(x) = x[:2].
    """
    return ukf_update_shared(ukf_prior(x, P, points), np.arange(x.shape[0]), z, R)


@dataclass(frozen=True)
class UkfPrior:
    """The measurement-independent part of the unscented update of a batch of priors."""

    x: np.ndarray  # (N, 4)
    P: np.ndarray  # (N, 4, 4)
    zp: np.ndarray  # (N, 2) predicted measurement
    S0: np.ndarray  # (N, 2, 2) its covariance before R is added
    Pxz: np.ndarray  # (N, 4, 2) state-measurement cross covariance


def ukf_prior(x: np.ndarray, P: np.ndarray, points: MerweWeights = MerweWeights()) -> UkfPrior:
    """Sigma points and unscented moments of priors x (N, 4), P (N, 4, 4).

    With h(x) = x[:2] none of this depends on the measurement, so one prior serves all its
    (track, measurement) hypotheses (``ukf_update_shared``).
    """
    wm, wc = points._weights  # read only here
    sig = points.sigma_points(x, P)  # (N, 9, 4)
    sig_h = sig[..., 0:2]  # h applied to every sigma point
    zp = sig_h.swapaxes(1, 2) @ wm  # (N, 2)
    dz = sig_h - zp[:, None, :]
    dzw = (dz * wc[None, :, None]).swapaxes(1, 2)  # (N, 2, 9)
    S0 = dzw @ dz
    dx = sig - x[:, None, :]
    Pxz = (dx * wc[None, :, None]).swapaxes(1, 2) @ dz  # (N, 4, 2)
    return UkfPrior(x, P, zp, S0, Pxz)


def ukf_update_shared(
    prior: UkfPrior, index: np.ndarray, z: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unscented update of hypotheses: prior ``index`` (H,) with measurement z (H, 2), R (H, 2, 2).

    Equals ``ukf_update(prior.x[index], prior.P[index], z, R)`` exactly (the same operations).
    """
    S = prior.S0[index] + R
    K = prior.Pxz[index] @ inv2(S)
    y = z - prior.zp[index]
    x_new = prior.x[index] + (K @ y[:, :, None])[..., 0]
    P_new = prior.P[index] - K @ S @ K.swapaxes(1, 2)
    return x_new, P_new
