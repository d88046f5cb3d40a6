"""The trust stage's fast paths give exactly what the plain formulations give."""

from __future__ import annotations

import numpy as np
import pytest
from defense_synth import SyntheticScene

from conclave_env.defense.fusion import _first_index, _unique_inverse
from conclave_env.defense.jpda import _enumerate_small, pair_components
from conclave_env.defense.measurements import build_measurements
from conclave_env.defense.minimums import AccuracyFloor
from conclave_env.defense.online_flag import median
from conclave_env.defense.ukf import MerweWeights, ukf_prior, ukf_update, ukf_update_shared
from conclave_env.sensing.visibility import box_corners, visible_fraction, wrap


def dense_visible_fraction(sensor_xy, center, length, width, heading, valid, self_index, n_rays):
    """Every ray against every box (the formulation before the angular pre-test)."""
    corners = box_corners(center, length, width, heading)
    rel_c = center[..., None, :, :] - sensor_xy[..., :, None, :]
    dist = np.hypot(rel_c[..., 0], rel_c[..., 1])
    c_bear = np.arctan2(rel_c[..., 1], rel_c[..., 0])
    rel_k = corners[..., None, :, :, :] - sensor_xy[..., :, None, None, :]
    k_bear = wrap(np.arctan2(rel_k[..., 1], rel_k[..., 0]) - c_bear[..., None])
    lo, hi = k_bear.min(-1), k_bear.max(-1)
    n = center.shape[-2]
    usable = valid[..., None, :] & ~(np.arange(n) == self_index[..., :, None])
    t = (np.arange(n_rays) + 0.5) / n_rays
    rays = c_bear[..., None] + lo[..., None] + (hi - lo)[..., None] * t
    d = wrap(rays[..., :, :, None] - c_bear[..., None, None, :])
    inside = (d >= lo[..., None, None, :]) & (d <= hi[..., None, None, :])
    nearer = dist[..., None, :] < dist[..., :, None]
    blocker = nearer & usable[..., None, :] & ~np.eye(n, dtype=bool)
    blocked = (inside & blocker[..., :, None, :]).any(-1)
    return np.where(usable, 1.0 - blocked.mean(-1), 0.0)


@pytest.mark.parametrize("seed", range(40))
def test_visible_fraction_equals_dense(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_s, n = int(rng.integers(1, 8)), int(rng.integers(1, 30))
    lead = (2,) if seed % 3 == 0 else ()
    ext = rng.uniform(5, 80)
    sxy = rng.uniform(-ext, ext, lead + (n_s, 2))
    c = rng.uniform(-ext, ext, lead + (n, 2))
    if seed % 4 == 0:  # sensors inside boxes
        k = min(n_s, n)
        c[..., :k, :] = sxy[..., :k, :]
    args = (
        sxy,
        c,
        rng.uniform(0.5, 12, lead + (n,)),
        rng.uniform(0.5, 4, lead + (n,)),
        rng.uniform(-4, 4, lead + (n,)),
        rng.random(lead + (n,)) < 0.9,
        rng.integers(-1, n, lead + (n_s,)),
        int(rng.choice([4, 8, 16])),
    )
    assert np.array_equal(visible_fraction(*args), dense_visible_fraction(*args))


def test_shared_ukf_prior_equals_per_hypothesis_update() -> None:
    rng = np.random.default_rng(5)
    n_t, n_h = 7, 30
    x = rng.normal(0, 10, (n_t, 4))
    A = rng.normal(size=(n_t, 4, 4))
    P = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(4)
    t = rng.integers(0, n_t, n_h)
    z = x[t, :2] + rng.normal(0, 2, (n_h, 2))
    B = rng.normal(size=(n_h, 2, 2))
    R = B @ B.transpose(0, 2, 1) + 0.05 * np.eye(2)
    pts = MerweWeights(alpha=0.5)
    xs, Ps = ukf_update_shared(ukf_prior(x, P, pts), t, z, R)
    xr, Pr = ukf_update(x[t], P[t], z, R, pts)
    assert np.array_equal(xs, xr) and np.array_equal(Ps, Pr)


def test_unique_inverse_and_components_match_unique() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        key = rng.integers(0, 40, rng.integers(1, 60))
        u, inv = _unique_inverse(key, 40)
        ru, rinv = np.unique(key, return_inverse=True)
        assert np.array_equal(u, ru) and np.array_equal(inv, rinv)
        row, col = rng.integers(0, 15, 25), rng.integers(0, 15, 25)
        comp = pair_components(row, col)
        # same partition, numbered by each component's first edge
        first = np.unique(comp, return_index=True)[1]
        assert np.all(np.diff(first) > 0) and comp.max() + 1 == first.size
        for a in range(25):
            same = (row == row[a]) | (col == col[a])
            assert np.all(comp[same] == comp[a])


def test_two_column_enumeration_equals_recursion() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 7))
        r = rng.integers(0, 3, n).tolist()
        c = rng.integers(0, 2, n).tolist()
        c[0], c[-1] = 0, 1 if n > 1 else 0
        ratio = rng.exponential(5.0, n).tolist()
        n_c = max(c) + 1
        got = _enumerate_small(r, c, ratio, n_c)
        # brute force over assignments of each column (None = clutter)
        opts = [[None] + [p for p in range(n) if c[p] == j] for j in range(n_c)]
        marg, total = np.zeros(n), 0.0
        for ev in np.array(np.meshgrid(*[range(len(o)) for o in opts])).T.reshape(-1, n_c):
            chosen = [opts[j][k] for j, k in enumerate(ev) if opts[j][k] is not None]
            if len({r[p] for p in chosen}) < len(chosen):
                continue
            w = float(np.prod([ratio[p] for p in chosen]))
            total += w
            marg[chosen] += w
        np.testing.assert_allclose(got, marg / total, rtol=1e-12)


def test_median_is_numpy_median_bitwise() -> None:
    rng = np.random.default_rng(8)
    for _ in range(2000):
        v = rng.lognormal(size=int(rng.integers(1, 30))) * 10.0 ** rng.uniform(-6, 6)
        got, want = median(v), np.median(v)
        assert type(got) is np.float64 and got.tobytes() == want.tobytes()


def test_first_index_is_uniques_return_index() -> None:
    rng = np.random.default_rng(9)
    for _ in range(200):
        n = int(rng.integers(1, 12))
        lab = np.concatenate([np.arange(n), rng.integers(0, n, int(rng.integers(0, 30)))])
        rng.shuffle(lab)
        assert np.array_equal(_first_index(lab, n), np.unique(lab, return_index=True)[1])


def test_round_track_floor_rows_equal_the_per_row_floor() -> None:
    """The once-per-round floor of every row, indexed, equals the floor asked of those rows."""
    scene = SyntheticScene(np.random.default_rng(4), n_vehicles=14, n_cavs=4, n_cis=2)
    floor = AccuracyFloor(scene.participants)
    rng = np.random.default_rng(5)
    for k in range(6):
        meas = build_measurements(scene.reports(k), scene.participants)
        full = floor.round_track_floor(meas)
        loc = floor.localization_floor(meas)
        for n in (1, 2, len(meas)):
            rows = np.sort(rng.choice(len(meas), size=n, replace=False))
            assert np.array_equal(full[rows], floor.track_floor(meas, loc, rows))
        scene.step()
