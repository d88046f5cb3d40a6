"""Field of view, range and occlusion of boxes, vectorized over sensors and objects.

Occlusion is modelled in the ground plane: each box subtends an angular interval from the
sensor; the visible fraction of a target is the share of ``n_rays`` rays, spread evenly over its
interval, that no nearer box blocks (nearer = smaller centre distance). Exact up to the ray
spacing, with no per-object Python loop. The defense uses the same model for existence voting
and TruPercept's visibility.
"""

from __future__ import annotations

import functools

import numpy as np

#: slack of the angular pre-test of occluders (radians), far above the rounding of the bearings
_CULL_MARGIN = 1e-9
#: corner signs of a box along its length and its width
_LENGTH_SIGN = np.array([1, 1, -1, -1])
_WIDTH_SIGN = np.array([1, -1, -1, 1])


@functools.lru_cache(maxsize=8)
def _ray_fractions(n_rays: int) -> np.ndarray:
    """Where the rays cross a target's interval, as fractions of it (read-only)."""
    t = (np.arange(n_rays) + 0.5) / n_rays
    t.flags.writeable = False
    return t


@functools.lru_cache(maxsize=8)
def _ray_index(n_rays: int) -> np.ndarray:
    r = np.arange(n_rays)
    r.flags.writeable = False
    return r


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def box_corners(
    center: np.ndarray, length: np.ndarray, width: np.ndarray, heading: np.ndarray
) -> np.ndarray:
    """Corners of oriented boxes: shape ``center.shape[:-1] + (4, 2)``."""
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    hl = (length / 2)[..., None] * _LENGTH_SIGN
    hw = (width / 2)[..., None] * _WIDTH_SIGN
    return np.stack([c * hl - s * hw, s * hl + c * hw], -1) + center[..., None, :]


def in_fov_and_range(
    sensor_xy: np.ndarray,
    sensor_heading: np.ndarray,
    fov_rad: np.ndarray,
    range_m: np.ndarray,
    points: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mask of points inside each sensor's FOV and range, with distance and bearing.

    ``sensor_*`` have shape (..., S) (xy: (..., S, 2)); ``points`` (..., N, 2).
    Returns (mask, distance, bearing), each (..., S, N).
    """
    rel = points[..., None, :, :] - sensor_xy[..., :, None, :]
    distance = np.hypot(rel[..., 0], rel[..., 1])
    bearing = np.arctan2(rel[..., 1], rel[..., 0])
    off_axis = np.abs(wrap(bearing - sensor_heading[..., :, None]))
    mask = (off_axis <= fov_rad[..., :, None] / 2) & (distance <= range_m[..., :, None])
    return mask, distance, bearing


def visible_fraction(
    sensor_xy: np.ndarray,
    center: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    heading: np.ndarray,
    valid: np.ndarray,
    self_index: np.ndarray,
    n_rays: int = 16,
) -> np.ndarray:
    """Fraction of each box's angular extent not hidden by a nearer box, per sensor.

    Shapes: ``sensor_xy`` (..., S, 2); boxes ``center`` (..., N, 2), ``length``/``width``/
    ``heading``/``valid`` (..., N); ``self_index`` (..., S) the box each sensor is mounted on
    (-1 for none), which neither is seen nor hides anything. Returns (..., S, N) in [0, 1];
    invalid boxes and a sensor's own box get 0.
    """
    corners = box_corners(center, length, width, heading)  # (..., N, 4, 2)
    rel_c = center[..., None, :, :] - sensor_xy[..., :, None, :]  # (..., S, N, 2)
    dist = np.hypot(rel_c[..., 0], rel_c[..., 1])
    c_bear = np.arctan2(rel_c[..., 1], rel_c[..., 0])  # (..., S, N)
    rel_k = corners[..., None, :, :, :] - sensor_xy[..., :, None, None, :]  # (..., S, N, 4, 2)
    k_bear = wrap(np.arctan2(rel_k[..., 1], rel_k[..., 0]) - c_bear[..., None])
    lo, hi = k_bear.min(-1), k_bear.max(-1)  # (..., S, N) half-extents around the centre
    n = center.shape[-2]
    idx = np.arange(n)
    own = idx == self_index[..., :, None]  # (..., S, N)
    usable = valid[..., None, :] & ~own
    # rays over each target's interval
    t = _ray_fractions(n_rays)
    rays = c_bear[..., None] + lo[..., None] + (hi - lo)[..., None] * t  # (..., S, N, R)
    nearer = dist[..., None, :] < dist[..., :, None]  # (..., S, N(target), K)
    blocker = nearer & usable[..., None, :] & (idx[:, None] != idx)
    # only (target, occluder) pairs whose angular intervals can meet are tested ray by ray: a
    # ray of j inside k's interval puts their centres at most ext_j + ext_k apart on the circle
    ext = np.maximum(-lo, hi)
    gap = np.abs(c_bear[..., :, None] - c_bear[..., None, :])  # in [0, 2 pi]
    near = np.minimum(gap, 2 * np.pi - gap)  # distance on the circle
    cand = (
        blocker
        & usable[..., :, None]
        & (near <= ext[..., :, None] + ext[..., None, :] + _CULL_MARGIN)
    )
    shape = cand.shape[:-1]  # (..., S, N), every input broadcast
    if c_bear.shape != shape:
        rays = np.broadcast_to(rays, shape + (n_rays,))
        c_bear, lo, hi = (np.broadcast_to(a, shape) for a in (c_bear, lo, hi))
    blocked = np.zeros(rays.shape, dtype=bool)
    pair = np.nonzero(cand)
    if pair[0].size:
        tgt, occ = pair[:-1], pair[:-2] + pair[-1:]
        # ray r of target j against occluder k: offset from k's centre bearing
        d = wrap(rays[tgt] - c_bear[occ][:, None])  # (pairs, R)
        inside = (d >= lo[occ][:, None]) & (d <= hi[occ][:, None])
        flat = np.ravel_multi_index(tgt, rays.shape[:-1])[:, None] * n_rays + _ray_index(n_rays)
        blocked.reshape(-1)[flat[inside]] = True
    frac = 1.0 - np.count_nonzero(blocked, axis=-1) / n_rays  # = blocked.mean(-1)
    return np.where(usable, frac, 0.0)
