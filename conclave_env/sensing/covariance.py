"""Parameterized measurement covariance (Andert et al., ITSC 2022; docs/environment.md).

A detection pipeline's error grows linearly with the distance d to the target, per axis of the
sensor-to-target line: sigma_along = b_d + x_d d, sigma_cross = b_r + x_r d, and
Sigma = R(theta) diag(sigma_along^2, sigma_cross^2) R(theta)^T with theta the bearing from the
sensor to the target and R the standard rotation. Everything broadcasts over leading axes.
"""

from __future__ import annotations

import numpy as np


def rotation(theta: np.ndarray) -> np.ndarray:
    """Standard 2-D rotation matrices, shape ``theta.shape + (2, 2)``."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty(np.shape(theta) + (2, 2))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    return out


def axis_sigmas(
    distance: np.ndarray, b_d: np.ndarray, x_d: np.ndarray, b_r: np.ndarray, x_r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Standard deviations along and across the line of sight at ``distance``."""
    return b_d + x_d * distance, b_r + x_r * distance


def oriented_covariance(
    sigma_along: np.ndarray, sigma_cross: np.ndarray, theta: np.ndarray
) -> np.ndarray:
    """R(theta) diag(sa^2, sc^2) R(theta)^T, written out per element (no matmul needed)."""
    return oriented_covariance_cs(sigma_along, sigma_cross, np.cos(theta), np.sin(theta))


def oriented_covariance_cs(
    sigma_along: np.ndarray, sigma_cross: np.ndarray, c: np.ndarray, s: np.ndarray
) -> np.ndarray:
    """``oriented_covariance`` from cos(theta) and sin(theta), for callers that have them."""
    a, b = sigma_along**2, sigma_cross**2
    cc, ss = c * c, s * s
    out = np.empty(np.broadcast_shapes(np.shape(a), np.shape(b), np.shape(c)) + (2, 2))
    np.add(cc * a, ss * b, out=out[..., 0, 0])
    np.add(ss * a, cc * b, out=out[..., 1, 1])
    np.multiply(c * s, a - b, out=out[..., 0, 1])
    out[..., 1, 0] = out[..., 0, 1]
    return out


def sample_oriented(
    rng: np.random.Generator, sigma_along: np.ndarray, sigma_cross: np.ndarray, theta: np.ndarray
) -> np.ndarray:
    """Draw errors from N(0, oriented_covariance(...)); shape ``theta.shape + (2,)``."""
    return sample_oriented_cs(rng, sigma_along, sigma_cross, np.cos(theta), np.sin(theta))


def sample_oriented_cs(
    rng: np.random.Generator,
    sigma_along: np.ndarray,
    sigma_cross: np.ndarray,
    c: np.ndarray,
    s: np.ndarray,
) -> np.ndarray:
    """``sample_oriented`` from cos(theta) and sin(theta) (the same draws, the same values)."""
    eps = rng.standard_normal(np.shape(c) + (2,))
    along, cross = eps[..., 0] * sigma_along, eps[..., 1] * sigma_cross
    out = np.empty(np.shape(c) + (2,))
    np.subtract(c * along, s * cross, out=out[..., 0])
    np.add(s * along, c * cross, out=out[..., 1])
    return out


def inv2(m: np.ndarray) -> np.ndarray:
    """Inverse of a stack of 2x2 matrices, closed form."""
    a, b, c, d = m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1]
    inv_det = 1.0 / (a * d - b * c)
    out = np.empty(m.shape)
    # the products written in place: d * inv_det, -b * inv_det, -c * inv_det, a * inv_det
    np.multiply(d, inv_det, out=out[..., 0, 0])
    np.multiply(np.negative(b), inv_det, out=out[..., 0, 1])
    np.multiply(np.negative(c), inv_det, out=out[..., 1, 0])
    np.multiply(a, inv_det, out=out[..., 1, 1])
    return out


def mahalanobis2(error: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis norm of ``error`` (..., 2) under ``cov`` (..., 2, 2)."""
    return np.einsum("...i,...ij,...j->...", error, inv2(cov), error)
