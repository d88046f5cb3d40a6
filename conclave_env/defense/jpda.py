"""JPDA marginal association probabilities over gated (track, measurement) pairs.

The association problem is a bipartite graph: rows (tracks) and columns (measurements), one edge
per gated pair with likelihood ratio ``r = P_D N(nu; 0, S) / (lambda (1 - P_D P_G))``. A joint
event assigns each measurement to at most one track and each track at most one measurement;
its weight is the product of the ratios of its assigned pairs. The marginal ``beta`` of a pair is
the weight share of the events that contain it. Connected components (clusters) are independent:
clusters with a single track or a single measurement have the closed form
``r / (1 + sum r)``, other small clusters are enumerated exactly,
large ones (more than ``max_exact`` rows or columns, or more than ``max_events`` joint events)
use loopy belief propagation (Williams and Lau, IEEE TAES 2014), exact on trees.
"""

from __future__ import annotations

import numpy as np

#: chi-square 0.99 quantile with 2 degrees of freedom
GATE_CHI2_99 = 9.21


def association_marginals(
    row: np.ndarray,
    col: np.ndarray,
    ratio: np.ndarray,
    n_rows: int,
    n_cols: int,
    max_exact: int = 8,
    max_events: int = 20000,
) -> np.ndarray:
    """Marginal probability of every gated pair (same order as ``row``/``col``/``ratio``).

    Missed-track and clutter probabilities are ``1 -`` the row or column sums.
    """
    n_pairs = row.shape[0]
    beta = np.zeros(n_pairs)
    if n_pairs == 0:
        return beta
    comp = pair_components(row, col)
    # star clusters (one track or one measurement, singletons included): closed form
    n_comp = int(comp.max()) + 1
    rows_in = _distinct_per_component(row, comp, n_comp)
    cols_in = _distinct_per_component(col, comp, n_comp)
    star = (rows_in[comp] == 1) | (cols_in[comp] == 1)
    total = np.bincount(comp, weights=ratio, minlength=n_comp)
    beta[star] = ratio[star] / (1.0 + total[comp[star]])
    rest = (~star).nonzero()[0]
    if rest.size == 0:
        return beta
    order = rest[comp[rest].argsort(kind="stable")]
    bounds = np.diff(comp[order]).nonzero()[0] + 1
    starts = [0, *bounds.tolist(), order.size]
    rows_l, cols_l, ratio_l = row[order].tolist(), col[order].tolist(), ratio[order].tolist()
    out = np.empty(order.size)
    for a, b in zip(starts[:-1], starts[1:], strict=True):  # one per non-trivial cluster
        if b - a <= SMALL_PAIRS:
            out[a:b] = _small(rows_l[a:b], cols_l[a:b], ratio_l[a:b])
        else:
            sl = order[a:b]
            out[a:b] = cluster_marginals(row[sl], col[sl], ratio[sl], max_exact, max_events)
    beta[order] = out
    return beta


#: clusters with at most this many pairs are enumerated in plain Python
SMALL_PAIRS = 12


def _small(rows: list, cols: list, ratio: list) -> list:
    """Exact marginals of a small cluster given as lists of global row/column ids."""
    rmap: dict = {}
    cmap: dict = {}
    r = [rmap.setdefault(v, len(rmap)) for v in rows]
    c = [cmap.setdefault(v, len(cmap)) for v in cols]
    return _enumerate_small(r, c, ratio, len(cmap))


def pair_components(row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Connected-component label (0..k-1) of every edge of a bipartite graph.

    Min-label propagation, vectorized; it takes as many sweeps as the clusters' diameter.
    """
    n = row.shape[0]
    label = np.arange(n)
    n_row, n_col = int(row.max()) + 1, int(col.max()) + 1
    while True:
        by_row = np.full(n_row, n)
        np.minimum.at(by_row, row, label)
        by_col = np.full(n_col, n)
        np.minimum.at(by_col, col, label)
        new = np.minimum(by_row[row], by_col[col])
        if not (new != label).any():
            break
        label = new
    # a component's label is its smallest edge index, which carries its own label: number the
    # components in that order (what np.unique(label, return_inverse=True) gives)
    root = label == np.arange(n)
    return (root.cumsum() - 1)[label]


def _distinct_per_component(key: np.ndarray, comp: np.ndarray, n_comp: int) -> np.ndarray:
    """Distinct values of ``key`` (non-negative ints, each within one component) per component."""
    comp_of = np.full(int(key.max()) + 1, -1)
    comp_of[key] = comp
    return np.bincount(comp_of[comp_of >= 0], minlength=n_comp)


def cluster_marginals(
    row: np.ndarray, col: np.ndarray, ratio: np.ndarray, max_exact: int = 8, max_events: int = 20000
) -> np.ndarray:
    """Marginals of one connected cluster: exact enumeration if small enough, else LBP."""
    rows, r_idx = np.unique(row, return_inverse=True)
    cols, c_idx = np.unique(col, return_inverse=True)
    if row.size <= SMALL_PAIRS:
        return np.array(_small(row.tolist(), col.tolist(), ratio.tolist()))
    if rows.size <= max_exact and cols.size <= max_exact:
        exact = _enumerate(r_idx, c_idx, ratio, rows.size, cols.size, max_events)
        if exact is not None:
            return exact
    return _lbp(r_idx, c_idx, ratio, rows.size, cols.size)


def _enumerate_small(r: list, c: list, ratio: list, n_c: int) -> list:
    """Exact marginals of a small cluster by depth-first enumeration in plain Python."""
    options = [[p for p in range(len(c)) if c[p] == j] for j in range(n_c)]
    marg = [0.0] * len(c)
    total = 0.0
    if n_c == 2:  # the common case, unrolled: the same events in the same order as ``visit``
        total += 1.0
        for q in options[1]:
            w = 1.0 * ratio[q]
            total += w
            marg[q] += w
        for p in options[0]:
            wp = 1.0 * ratio[p]
            total += wp
            marg[p] += wp
            for q in options[1]:
                if r[q] != r[p]:
                    w = wp * ratio[q]
                    total += w
                    marg[p] += w
                    marg[q] += w
        return [v / total for v in marg]
    chosen: list[int] = []

    def visit(j: int, used: int, w: float) -> None:
        nonlocal total
        if j == n_c:
            total += w
            for p in chosen:
                marg[p] += w
            return
        visit(j + 1, used, w)  # column j is clutter
        for p in options[j]:
            bit = 1 << r[p]
            if not used & bit:
                chosen.append(p)
                visit(j + 1, used | bit, w * ratio[p])
                chosen.pop()

    visit(0, 0, 1.0)
    return [v / total for v in marg]


def _enumerate(
    r: np.ndarray, c: np.ndarray, ratio: np.ndarray, n_r: int, n_c: int, max_events: int
) -> np.ndarray | None:
    """Exact marginals by enumerating feasible joint events; None if there are too many."""
    # events: (E, n_c) row assigned to each column (-1 = clutter), weight, used-row bitmask
    assign = np.zeros((1, 0), dtype=np.int64)
    weight = np.ones(1)
    used = np.zeros(1, dtype=np.int64)
    for j in range(n_c):
        opts = (c == j).nonzero()[0]  # pair indices of column j
        opt_rows = r[opts]
        # option -1 (clutter) keeps every event
        keep_a = [np.column_stack([assign, np.full(len(assign), -1)])]
        keep_w, keep_u = [weight], [used]
        for p, i in zip(opts, opt_rows, strict=True):
            free = (used >> i) & 1 == 0
            if not free.any():
                continue
            keep_a.append(np.column_stack([assign[free], np.full(int(free.sum()), i)]))
            keep_w.append(weight[free] * ratio[p])
            keep_u.append(used[free] | (1 << int(i)))
        assign = np.concatenate(keep_a)
        weight = np.concatenate(keep_w)
        used = np.concatenate(keep_u)
        if assign.shape[0] > max_events:
            return None
    total = weight.sum()
    hit = assign[:, c] == r[None, :]  # (E, pairs)
    return (weight[:, None] * hit).sum(0) / total


def _lbp(
    r: np.ndarray,
    c: np.ndarray,
    ratio: np.ndarray,
    n_r: int,
    n_c: int,
    iterations: int = 200,
    tol: float = 1e-10,
) -> np.ndarray:
    """Loopy belief propagation for association marginals (track-side normalisation)."""
    psi = np.zeros((n_r, n_c))
    psi[r, c] = ratio
    nu = np.ones((n_r, n_c))
    for _ in range(iterations):
        pn = psi * nu
        mu = psi / (1.0 + pn.sum(1, keepdims=True) - pn)
        nu_new = 1.0 / (1.0 + mu.sum(0, keepdims=True) - mu)
        done = np.max(np.abs(nu_new - nu)) < tol
        nu = nu_new
        if done:
            break
    pn = psi * nu
    marg = pn / (1.0 + pn.sum(1, keepdims=True))
    return marg[r, c]
