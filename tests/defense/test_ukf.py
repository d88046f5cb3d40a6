"""The batched EKF predict and UKF update against filterpy on the same inputs."""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from conclave_env.defense.ukf import MerweWeights, ekf_predict, process_noise, ukf_update


def random_case(seed: int, n: int):
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 10, (n, 4))
    A = rng.normal(size=(n, 4, 4))
    P = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(4)
    z = x[:, :2] + rng.normal(0, 2, (n, 2))
    B = rng.normal(size=(n, 2, 2))
    R = B @ B.transpose(0, 2, 1) + 0.05 * np.eye(2)
    return x, P, z, R


def filterpy_update(x, P, z, R, pts: MerweWeights):
    sp = MerweScaledSigmaPoints(4, alpha=pts.alpha, beta=pts.beta, kappa=pts.kappa)
    f = UnscentedKalmanFilter(4, 2, 1.0, hx=lambda s: s[:2], fx=lambda s, dt: s, points=sp)
    f.x, f.P = x.copy(), P.copy()
    f.sigmas_f = sp.sigma_points(f.x, f.P)
    f.update(z, R=R)
    return f.x, f.P


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    alpha=st.sampled_from([1.0, 0.5, 0.3]),
    kappa=st.sampled_from([0.0, -1.0, 1.0]),
)
def test_ukf_update_matches_filterpy(seed: int, alpha: float, kappa: float) -> None:
    pts = MerweWeights(alpha=alpha, beta=2.0, kappa=kappa)
    x, P, z, R = random_case(seed, 6)
    xs, Ps = ukf_update(x, P, z, R, pts)
    for i in range(len(x)):
        fx, fP = filterpy_update(x[i], P[i], z[i], R[i], pts)
        np.testing.assert_allclose(xs[i], fx, rtol=0, atol=1e-9)
        np.testing.assert_allclose(Ps[i], fP, rtol=0, atol=1e-9)


def test_sigma_points_match_filterpy() -> None:
    x, P, _, _ = random_case(3, 4)
    pts = MerweWeights(alpha=0.5, kappa=1.0)
    sp = MerweScaledSigmaPoints(4, alpha=0.5, beta=2.0, kappa=1.0)
    ours = pts.sigma_points(x, P)
    wm, wc = pts.weights()
    np.testing.assert_allclose(wm, sp.Wm, atol=1e-12)
    np.testing.assert_allclose(wc, sp.Wc, atol=1e-12)
    for i in range(4):
        np.testing.assert_allclose(ours[i], sp.sigma_points(x[i], P[i]), atol=1e-9)


def test_ekf_predict_matches_filterpy_kalman() -> None:
    x, P, _, _ = random_case(5, 3)
    dt, accel = 0.7, 1.5
    xs, Ps = ekf_predict(x, P, dt, accel)
    for i in range(3):
        kf = KalmanFilter(4, 2)
        kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], float)
        kf.Q = Q_discrete_white_noise(2, dt, accel**2, block_size=2, order_by_dim=False)
        kf.x, kf.P = x[i].copy(), P[i].copy()
        kf.predict()
        np.testing.assert_allclose(xs[i], kf.x, atol=1e-9)
        np.testing.assert_allclose(Ps[i], kf.P, atol=1e-9)
    q = Q_discrete_white_noise(2, dt, accel**2, block_size=2, order_by_dim=False)
    np.testing.assert_allclose(process_noise(dt, accel), q, atol=1e-12)


def test_ukf_linear_measurement_equals_kalman() -> None:
    """With h(x) = x[:2] the unscented update is the exact Kalman update."""
    x, P, z, R = random_case(11, 5)
    xs, Ps = ukf_update(x, P, z, R)
    H = np.eye(2, 4)
    for i in range(5):
        S = H @ P[i] @ H.T + R[i]
        K = P[i] @ H.T @ np.linalg.inv(S)
        np.testing.assert_allclose(xs[i], x[i] + K @ (z[i] - x[i, :2]), atol=1e-9)
        np.testing.assert_allclose(Ps[i], P[i] - K @ S @ K.T, atol=1e-9)
