"""JPDA marginals: they sum to one and equal brute-force enumeration; LBP for large clusters."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from conclave_env.defense.jpda import association_marginals, cluster_marginals, pair_components


def brute_force(row, col, ratio, n_rows, n_cols):
    """Marginals by enumerating every assignment of columns to rows or clutter."""
    w = {(int(r), int(c)): float(x) for r, c, x in zip(row, col, ratio, strict=True)}
    marg = np.zeros(len(row))
    total = 0.0
    options = [[None] + [r for r in range(n_rows) if (r, c) in w] for c in range(n_cols)]
    for choice in itertools.product(*options):
        used = [r for r in choice if r is not None]
        if len(used) != len(set(used)):
            continue
        weight = np.prod([w[(r, c)] for c, r in enumerate(choice) if r is not None])
        total += weight
        for k, (r, c) in enumerate(zip(row, col, strict=True)):
            if choice[c] == r:
                marg[k] += weight
    return marg / total


@st.composite
def graphs(draw, max_rows=5, max_cols=5):
    n_r = draw(st.integers(1, max_rows))
    n_c = draw(st.integers(1, max_cols))
    mask = draw(st.lists(st.booleans(), min_size=n_r * n_c, max_size=n_r * n_c))
    pairs = [(r, c) for r in range(n_r) for c in range(n_c) if mask[r * n_c + c]]
    if not pairs:
        pairs = [(0, 0)]
    ratios = draw(st.lists(st.floats(1e-3, 1e4), min_size=len(pairs), max_size=len(pairs)))
    row = np.array([p[0] for p in pairs])
    col = np.array([p[1] for p in pairs])
    return row, col, np.array(ratios), n_r, n_c


@settings(max_examples=150, deadline=None)
@given(graphs())
def test_marginals_equal_brute_force(g) -> None:
    row, col, ratio, n_r, n_c = g
    beta = association_marginals(row, col, ratio, n_r, n_c)
    np.testing.assert_allclose(beta, brute_force(row, col, ratio, n_r, n_c), rtol=1e-9, atol=1e-12)


def brute_force_unassigned(row, col, ratio, n_rows, n_cols):
    """P(track missed) per row and P(clutter) per column, by enumerating the joint events."""
    w = {(int(r), int(c)): float(x) for r, c, x in zip(row, col, ratio, strict=True)}
    missed, clutter, total = np.zeros(n_rows), np.zeros(n_cols), 0.0
    options = [[None] + [r for r in range(n_rows) if (r, c) in w] for c in range(n_cols)]
    for choice in itertools.product(*options):
        used = [r for r in choice if r is not None]
        if len(used) != len(set(used)):
            continue
        weight = np.prod([w[(r, c)] for c, r in enumerate(choice) if r is not None])
        total += weight
        missed[[r for r in range(n_rows) if r not in used]] += weight
        clutter[[c for c, r in enumerate(choice) if r is None]] += weight
    return missed / total, clutter / total


@settings(max_examples=100, deadline=None)
@given(graphs(5, 5))
def test_marginals_and_their_complements_are_event_probabilities(g) -> None:
    """1 - row sum is P(track missed), 1 - column sum is P(clutter): both counted independently."""
    row, col, ratio, n_r, n_c = g
    beta = association_marginals(row, col, ratio, n_r, n_c)
    assert (beta >= 0).all() and (beta <= 1 + 1e-12).all()
    by_row = np.bincount(row, weights=beta, minlength=n_r)
    by_col = np.bincount(col, weights=beta, minlength=n_c)
    missed, clutter = brute_force_unassigned(row, col, ratio, n_r, n_c)
    np.testing.assert_allclose(1 - by_row, missed, atol=1e-9)
    np.testing.assert_allclose(1 - by_col, clutter, atol=1e-9)


def test_numpy_enumeration_path_matches_brute_force() -> None:
    """Clusters with more than 12 pairs take the vectorized enumeration."""
    rng = np.random.default_rng(0)
    n_r, n_c = 4, 5
    row, col = (a.ravel() for a in np.meshgrid(np.arange(n_r), np.arange(n_c), indexing="ij"))
    ratio = rng.uniform(0.1, 50, row.size)
    beta = cluster_marginals(row, col, ratio)
    np.testing.assert_allclose(beta, brute_force(row, col, ratio, n_r, n_c), rtol=1e-9)


def test_lbp_exact_on_trees_and_close_on_loops() -> None:
    rng = np.random.default_rng(1)
    # a path (tree): rows 0-1-2 chained through columns
    row, col = np.array([0, 0, 1, 1, 2]), np.array([0, 1, 1, 2, 2])
    ratio = rng.uniform(0.5, 20, 5)
    lbp = cluster_marginals(row, col, ratio, max_exact=0)
    np.testing.assert_allclose(lbp, brute_force(row, col, ratio, 3, 3), atol=1e-8)
    # a dense 5x5 cluster (loopy): approximate
    row, col = (a.ravel() for a in np.meshgrid(np.arange(5), np.arange(5), indexing="ij"))
    ratio = rng.uniform(0.1, 30, row.size)
    lbp = cluster_marginals(row, col, ratio, max_exact=0)
    assert np.abs(lbp - brute_force(row, col, ratio, 5, 5)).max() < 0.05


def test_large_cluster_is_bounded_and_consistent() -> None:
    """A 12x12 cluster exceeds the exact bound: LBP gives valid marginals quickly."""
    rng = np.random.default_rng(2)
    row, col = (a.ravel() for a in np.meshgrid(np.arange(12), np.arange(12), indexing="ij"))
    ratio = rng.uniform(0.1, 10, row.size)
    beta = association_marginals(row, col, ratio, 12, 12)
    assert (beta >= 0).all()
    # probabilities of disjoint events: no track and no measurement is assigned more than once
    assert (np.bincount(row, weights=beta) <= 1 + 1e-9).all()
    assert (np.bincount(col, weights=beta) <= 1 + 1e-9).all()


@settings(max_examples=40, deadline=None)
@given(graphs(7, 7))
def test_lbp_marginals_are_probabilities_from_both_sides(g) -> None:
    """LBP normalises on the track side; at its fixed point the measurement side sums to <= 1 too
    (accuracy on loops is approximate: test_lbp_exact_on_trees_and_close_on_loops)."""
    row, col, ratio, n_r, n_c = g
    lbp = cluster_marginals(row, col, ratio, max_exact=0)
    assert (lbp >= 0).all()
    assert (np.bincount(row, weights=lbp) <= 1 + 1e-9).all()
    assert (np.bincount(col, weights=lbp) <= 1 + 1e-6).all()


def test_components() -> None:
    row = np.array([0, 1, 1, 5, 7])
    col = np.array([0, 0, 3, 4, 4])
    lab = pair_components(row, col)
    assert lab[0] == lab[1] == lab[2] and lab[3] == lab[4] and lab[0] != lab[3]
