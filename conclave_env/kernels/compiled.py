"""Numba kernels of the round's hot numeric stages, each the loop form of a numpy reference.

Every kernel names the reference it stands for and does the same arithmetic, element by
element, in the same order where numpy's order is defined (elementwise operations are the same
IEEE operations, so they give the same bits; sums, matrix products and the transcendentals
``exp``, ``log``, ``arctan2``, ``hypot``, ``sin`` and ``cos`` may differ in the last bits). No
``fastmath``: LLVM then neither reassociates nor fuses multiply-adds. Inputs are C-contiguous
float64 / int64 / bool arrays (the callers convert), so each kernel compiles once.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True}


# --------------------------------------------------------------------------- sensing
@numba.njit(**_JIT)
def local_kf(z, r, seen, dt, q, prior_var):  # pragma: no cover - compiled
    """``BatchedCV``'s frame loop in ``SensingPipeline._local_fusion``: for each frame, predict
    (after the first), then start (first detection) or Kalman-update every seen filter.

    z (F, B, 2), r (F, B, 2, 2), seen (F, B) -> x (B, 4), P (B, 4, 4).
    """
    n_f, n_b = seen.shape
    x = np.zeros((n_b, 4))
    P = np.zeros((n_b, 4, 4))
    started = np.zeros(n_b, dtype=np.bool_)
    for b in range(n_b):
        P[b, 0, 0] = 1.0
        P[b, 1, 1] = 1.0
        P[b, 2, 2] = prior_var
        P[b, 3, 3] = prior_var
    for f in range(n_f):
        for b in range(n_b):
            xb = x[b]
            Pb = P[b]
            if f:
                xb[0] += dt * xb[2]
                xb[1] += dt * xb[3]
                for i in range(4):
                    Pb[i, 0] += dt * Pb[i, 2]
                    Pb[i, 1] += dt * Pb[i, 3]
                for j in range(4):
                    Pb[0, j] += dt * Pb[2, j]
                    Pb[1, j] += dt * Pb[3, j]
                for i in range(4):
                    for j in range(4):
                        Pb[i, j] += q[i, j]
            if not seen[f, b]:
                continue
            if not started[b]:
                started[b] = True
                xb[0] = z[f, b, 0]
                xb[1] = z[f, b, 1]
                xb[2] = 0.0
                xb[3] = 0.0
                for i in range(4):
                    for j in range(4):
                        Pb[i, j] = 0.0
                Pb[0, 0] = r[f, b, 0, 0]
                Pb[0, 1] = r[f, b, 0, 1]
                Pb[1, 0] = r[f, b, 1, 0]
                Pb[1, 1] = r[f, b, 1, 1]
                Pb[2, 2] = prior_var
                Pb[3, 3] = prior_var
                continue
            y0 = z[f, b, 0] - xb[0]
            y1 = z[f, b, 1] - xb[1]
            sa = Pb[0, 0] + r[f, b, 0, 0]
            sb = Pb[0, 1] + r[f, b, 0, 1]
            sc = Pb[1, 0] + r[f, b, 1, 0]
            sd = Pb[1, 1] + r[f, b, 1, 1]
            inv_det = 1.0 / (sa * sd - sb * sc)
            i00, i01, i10, i11 = sd * inv_det, -sb * inv_det, -sc * inv_det, sa * inv_det
            K = np.empty((4, 2))
            for i in range(4):
                K[i, 0] = Pb[i, 0] * i00 + Pb[i, 1] * i10
                K[i, 1] = Pb[i, 0] * i01 + Pb[i, 1] * i11
            dP = np.empty((4, 4))
            for i in range(4):
                for j in range(4):
                    dP[i, j] = K[i, 0] * Pb[0, j] + K[i, 1] * Pb[1, j]
            for i in range(4):
                xb[i] = xb[i] + (K[i, 0] * y0 + K[i, 1] * y1)
                for j in range(4):
                    Pb[i, j] = Pb[i, j] - dP[i, j]
    return x, P


@numba.njit(**_JIT)
def _wrap(a):  # pragma: no cover - compiled
    return (a + math.pi) % (2 * math.pi) - math.pi


@numba.njit(**_JIT)
def visible_fraction(
    sensor_xy, center, length, width, heading, valid, self_index, n_rays, cull
):  # pragma: no cover - compiled
    """``conclave_env.sensing.visibility.visible_fraction`` of one frame: sensor_xy (S, 2),
    boxes center (N, 2), length, width, heading, valid (N,), self_index (S,) -> (S, N)."""
    n_s, n = sensor_xy.shape[0], center.shape[0]
    out = np.zeros((n_s, n))
    ls = (1.0, 1.0, -1.0, -1.0)
    ws = (1.0, -1.0, -1.0, 1.0)
    corners = np.empty((n, 4, 2))
    for j in range(n):
        c, s = math.cos(heading[j]), math.sin(heading[j])
        for k in range(4):
            hl = (length[j] / 2) * ls[k]
            hw = (width[j] / 2) * ws[k]
            corners[j, k, 0] = (c * hl - s * hw) + center[j, 0]
            corners[j, k, 1] = (s * hl + c * hw) + center[j, 1]
    dist = np.empty(n)
    bear = np.empty(n)
    lo = np.empty(n)
    hi = np.empty(n)
    ext = np.empty(n)
    usable = np.empty(n, dtype=np.bool_)
    blocked = np.empty(n_rays, dtype=np.bool_)
    rays = np.empty(n_rays)
    for si in range(n_s):
        sx, sy = sensor_xy[si, 0], sensor_xy[si, 1]
        for j in range(n):
            rx, ry = center[j, 0] - sx, center[j, 1] - sy
            dist[j] = math.hypot(rx, ry)
            bear[j] = math.atan2(ry, rx)
            mn, mx = np.inf, -np.inf
            for k in range(4):
                kb = _wrap(math.atan2(corners[j, k, 1] - sy, corners[j, k, 0] - sx) - bear[j])
                mn = min(mn, kb)
                mx = max(mx, kb)
            lo[j], hi[j] = mn, mx
            ext[j] = max(-mn, mx)
            usable[j] = valid[j] and j != self_index[si]
        for j in range(n):
            if not usable[j]:
                continue
            for r in range(n_rays):
                rays[r] = bear[j] + lo[j] + (hi[j] - lo[j]) * ((r + 0.5) / n_rays)
                blocked[r] = False
            for k in range(n):
                if k == j or not usable[k] or not dist[k] < dist[j]:
                    continue
                gap = abs(bear[j] - bear[k])
                if not min(gap, 2 * math.pi - gap) <= ext[j] + ext[k] + cull:
                    continue
                for r in range(n_rays):
                    d = _wrap(rays[r] - bear[k])
                    if d >= lo[k] and d <= hi[k]:
                        blocked[r] = True
            nb = 0
            for r in range(n_rays):
                nb += blocked[r]
            out[si, j] = 1.0 - nb / n_rays
    return out


# --------------------------------------------------------------------------- fusion
@numba.njit(**_JIT)
def _sym_inv4(a):  # pragma: no cover - compiled
    # np.linalg.inv solves A X = I with LAPACK's gesv: numba's solve is that call
    inv = np.linalg.solve(a, np.eye(4))
    out = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            out[i, j] = 0.5 * (inv[i, j] + inv[j, i])
    return out


@numba.njit(**_JIT)
def ukf_hypotheses(x, P, track, z, R, wm, wc, scale):  # pragma: no cover - compiled
    """``ukf_update_shared(ukf_prior(x, P), track, z, R)`` (conclave_env/defense/ukf.py):
    the unscented update of hypotheses (H,) of tracks x (T, 4), P (T, 4, 4); ``scale`` is
    n + lambda of the sigma points."""
    n_t, n_h = x.shape[0], track.shape[0]
    need = np.zeros(n_t, dtype=np.bool_)
    for h in range(n_h):
        need[track[h]] = True
    zp = np.zeros((n_t, 2))
    S0 = np.zeros((n_t, 2, 2))
    Pxz = np.zeros((n_t, 4, 2))
    sig = np.empty((9, 4))
    dz = np.empty((9, 2))
    for t in range(n_t):
        if not need[t]:
            continue
        L = np.linalg.cholesky(scale * P[t])
        for i in range(4):
            sig[0, i] = x[t, i]
            for k in range(4):
                sig[1 + k, i] = x[t, i] + L[i, k]
                sig[5 + k, i] = x[t, i] - L[i, k]
        for d in range(2):
            acc = 0.0
            for s in range(9):
                acc += sig[s, d] * wm[s]
            zp[t, d] = acc
        for s in range(9):
            dz[s, 0] = sig[s, 0] - zp[t, 0]
            dz[s, 1] = sig[s, 1] - zp[t, 1]
        for d in range(2):
            for e in range(2):
                acc = 0.0
                for s in range(9):
                    acc += (dz[s, d] * wc[s]) * dz[s, e]
                S0[t, d, e] = acc
        for i in range(4):
            for e in range(2):
                acc = 0.0
                for s in range(9):
                    acc += ((sig[s, i] - x[t, i]) * wc[s]) * dz[s, e]
                Pxz[t, i, e] = acc
    xs = np.empty((n_h, 4))
    Ps = np.empty((n_h, 4, 4))
    K = np.empty((4, 2))
    KS = np.empty((4, 2))
    for h in range(n_h):
        t = track[h]
        a = S0[t, 0, 0] + R[h, 0, 0]
        b = S0[t, 0, 1] + R[h, 0, 1]
        c = S0[t, 1, 0] + R[h, 1, 0]
        d = S0[t, 1, 1] + R[h, 1, 1]
        inv_det = 1.0 / (a * d - b * c)
        i00, i01, i10, i11 = d * inv_det, -b * inv_det, -c * inv_det, a * inv_det
        for i in range(4):
            K[i, 0] = Pxz[t, i, 0] * i00 + Pxz[t, i, 1] * i10
            K[i, 1] = Pxz[t, i, 0] * i01 + Pxz[t, i, 1] * i11
        y0 = z[h, 0] - zp[t, 0]
        y1 = z[h, 1] - zp[t, 1]
        for i in range(4):
            xs[h, i] = x[t, i] + (K[i, 0] * y0 + K[i, 1] * y1)
            KS[i, 0] = K[i, 0] * a + K[i, 1] * c
            KS[i, 1] = K[i, 0] * b + K[i, 1] * d
        for i in range(4):
            for j in range(4):
                Ps[h, i, j] = P[t, i, j] - (KS[i, 0] * K[j, 0] + KS[i, 1] * K[j, 1])
    return xs, Ps


@numba.njit(**_JIT)
def pda_information(x, P, track, reporter, beta, xp, Pp, n_part):  # pragma: no cover - compiled
    """``GlobalFusion._update`` after the hypotheses: the PDA merge per (track, reporter) and
    the information-form combination of the reporters' gains (conclave_env/defense/fusion.py).

    Tracks x (T, 4), P (T, 4, 4); kept hypotheses (H,) with their UKF posteriors xp, Pp.
    """
    n_t, n_h = x.shape[0], track.shape[0]
    # groups: the distinct keys track * n_part + reporter, in increasing order
    n_keys = n_t * n_part
    gid = np.full(n_keys, -1, dtype=np.int64)
    for h in range(n_h):
        gid[track[h] * n_part + reporter[h]] = 0
    n_g = 0
    for k in range(n_keys):
        if gid[k] >= 0:
            gid[k] = n_g
            n_g += 1
    g_track = np.empty(n_g, dtype=np.int64)
    for k in range(n_keys):
        if gid[k] >= 0:
            g_track[gid[k]] = k // n_part
    g = np.empty(n_h, dtype=np.int64)
    for h in range(n_h):
        g[h] = gid[track[h] * n_part + reporter[h]]
    bsum = np.zeros(n_g)
    n_hyp = np.zeros(n_g, dtype=np.int64)
    for h in range(n_h):
        bsum[g[h]] += beta[h]
        n_hyp[g[h]] += 1
    b0 = np.empty(n_g)
    for q in range(n_g):
        b0[q] = min(max(1.0 - bsum[q], 0.0), 1.0)
    xg = np.empty((n_g, 4))
    for q in range(n_g):
        for i in range(4):
            xg[q, i] = b0[q] * x[g_track[q], i]
    for h in range(n_h):
        for i in range(4):
            xg[g[h], i] += beta[h] * xp[h, i]
    Pg = np.empty((n_g, 4, 4))
    for q in range(n_g):
        t = g_track[q]
        for i in range(4):
            di = x[t, i] - xg[q, i]
            for j in range(4):
                Pg[q, i, j] = b0[q] * (P[t, i, j] + di * (x[t, j] - xg[q, j]))
    for h in range(n_h):
        q = g[h]
        for i in range(4):
            di = xp[h, i] - xg[q, i]
            for j in range(4):
                Pg[q, i, j] += beta[h] * (Pp[h, i, j] + di * (xp[h, j] - xg[q, j]))
    Y0 = np.empty((n_t, 4, 4))
    for t in range(n_t):
        Y0[t] = _sym_inv4(P[t])
    Y = Y0.copy()
    y = np.empty((n_t, 4))
    for t in range(n_t):
        for i in range(4):
            acc = 0.0
            for j in range(4):
                acc += Y0[t, i, j] * x[t, j]
            y[t, i] = acc
    touched = np.zeros(n_t, dtype=np.bool_)
    gain = np.empty((4, 4))
    for q in range(n_g):
        t = g_track[q]
        touched[t] = True
        Yg = _sym_inv4(Pg[q])
        for i in range(4):
            for j in range(4):
                gain[i, j] = Yg[i, j] - Y0[t, i, j]
        sym = np.empty((4, 4))
        for i in range(4):
            for j in range(4):
                sym[i, j] = 0.5 * (gain[i, j] + gain[j, i])
        if n_hyp[q] > 1 or b0[q] > 0.1:
            w, v = np.linalg.eigh(sym)
            for i in range(4):
                for k in range(4):
                    acc = 0.0
                    for j in range(4):
                        acc += v[i, j] * max(w[j], 0.0) * v[k, j]
                    sym[i, k] = acc
        for i in range(4):
            a1 = 0.0
            a2 = 0.0
            for j in range(4):
                a1 += Yg[i, j] * xg[q, j]
                a2 += Y0[t, i, j] * x[t, j]
            y[t, i] += a1 - a2
            for j in range(4):
                Y[t, i, j] += sym[i, j]
    x_new = x.copy()
    P_new = P.copy()
    for t in range(n_t):
        if not touched[t]:
            continue
        Pt = _sym_inv4(Y[t])
        P_new[t] = Pt
        for i in range(4):
            acc = 0.0
            for j in range(4):
                acc += Pt[i, j] * y[t, j]
            x_new[t, i] = acc
    return x_new, P_new


# --------------------------------------------------------------------------- association
@numba.njit(**_JIT)
def _find(parent, i):  # pragma: no cover - compiled
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@numba.njit(**_JIT)
def _components(row, col, n_rows, n_cols):  # pragma: no cover - compiled
    """``jpda.pair_components``: each edge's component, numbered by its smallest edge index."""
    n = row.shape[0]
    parent = np.arange(n)
    by_row = np.full(n_rows, -1, dtype=np.int64)
    by_col = np.full(n_cols, -1, dtype=np.int64)
    for e in range(n):
        for first in (by_row[row[e]], by_col[col[e]]):
            if first >= 0:
                a, b = _find(parent, first), _find(parent, e)
                if a != b:
                    parent[max(a, b)] = min(a, b)
        if by_row[row[e]] < 0:
            by_row[row[e]] = e
        if by_col[col[e]] < 0:
            by_col[col[e]] = e
    comp = np.empty(n, dtype=np.int64)
    number = np.full(n, -1, dtype=np.int64)
    k = 0
    for e in range(n):
        root = _find(parent, e)
        if number[root] < 0:
            number[root] = k
            k += 1
        comp[e] = number[root]
    return comp, k


@numba.njit(**_JIT)
def _exact(r, c, ratio, n_r, n_c, max_events):  # pragma: no cover - compiled
    """``jpda._enumerate``: marginals by enumerating the joint events column by column (the
    same events in the same order); an empty array if there are more than ``max_events``."""
    n_p = r.shape[0]
    cap = 1
    assign = np.full((1, n_c), -1, dtype=np.int64)
    weight = np.ones(1)
    used = np.zeros(1, dtype=np.int64)
    n_e = 1
    for j in range(n_c):
        count = n_e
        for p in range(n_p):
            if c[p] != j:
                continue
            for e in range(n_e):
                if not (used[e] >> r[p]) & 1:
                    count += 1
        if count > max_events:
            return np.empty(0)
        cap = count
        a2 = np.empty((cap, n_c), dtype=np.int64)
        w2 = np.empty(cap)
        u2 = np.empty(cap, dtype=np.int64)
        a2[:n_e] = assign[:n_e]
        w2[:n_e] = weight[:n_e]
        u2[:n_e] = used[:n_e]
        k = n_e
        for p in range(n_p):
            if c[p] != j:
                continue
            for e in range(n_e):
                if not (used[e] >> r[p]) & 1:
                    a2[k] = assign[e]
                    a2[k, j] = r[p]
                    w2[k] = weight[e] * ratio[p]
                    u2[k] = used[e] | (1 << r[p])
                    k += 1
        assign, weight, used, n_e = a2, w2, u2, k
    total = 0.0
    for e in range(n_e):
        total += weight[e]
    marg = np.zeros(n_p)
    for e in range(n_e):
        for p in range(n_p):
            if assign[e, c[p]] == r[p]:
                marg[p] += weight[e]
    return marg / total


@numba.njit(**_JIT)
def _lbp(r, c, ratio, n_r, n_c, iterations, tol):  # pragma: no cover - compiled
    """``jpda._lbp``: loopy belief propagation, track-side normalisation."""
    psi = np.zeros((n_r, n_c))
    for p in range(r.shape[0]):
        psi[r[p], c[p]] = ratio[p]
    nu = np.ones((n_r, n_c))
    mu = np.empty((n_r, n_c))
    for _ in range(iterations):
        for i in range(n_r):
            acc = 0.0
            for j in range(n_c):
                acc += psi[i, j] * nu[i, j]
            for j in range(n_c):
                mu[i, j] = psi[i, j] / (1.0 + acc - psi[i, j] * nu[i, j])
        change = 0.0
        for j in range(n_c):
            acc = 0.0
            for i in range(n_r):
                acc += mu[i, j]
            for i in range(n_r):
                new = 1.0 / (1.0 + acc - mu[i, j])
                change = max(change, abs(new - nu[i, j]))
                nu[i, j] = new
        if change < tol:
            break
    out = np.empty(r.shape[0])
    for p in range(r.shape[0]):
        i = r[p]
        acc = 0.0
        for j in range(n_c):
            acc += psi[i, j] * nu[i, j]
        out[p] = psi[i, c[p]] * nu[i, c[p]] / (1.0 + acc)
    return out


@numba.njit(**_JIT)
def _local_ids(v):  # pragma: no cover - compiled
    """``np.unique(v, return_inverse=True)``'s inverse and size."""
    order = np.sort(v)
    uniq = np.empty(v.shape[0], dtype=np.int64)
    n = 0
    for x in order:
        if n == 0 or uniq[n - 1] != x:
            uniq[n] = x
            n += 1
    inv = np.searchsorted(uniq[:n], v)
    return inv, n


@numba.njit(**_JIT)
def marginals(row, col, ratio, n_rows, n_cols, max_exact, max_events, small_pairs):
    # pragma: no cover - compiled
    """``jpda.association_marginals``: the JPDA marginal of every gated pair."""
    n = row.shape[0]
    beta = np.zeros(n)
    if n == 0:
        return beta
    comp, n_comp = _components(row, col, n_rows, n_cols)
    total = np.zeros(n_comp)
    rows_in = np.zeros(n_comp, dtype=np.int64)
    cols_in = np.zeros(n_comp, dtype=np.int64)
    seen_r = np.zeros(n_rows, dtype=np.bool_)
    seen_c = np.zeros(n_cols, dtype=np.bool_)
    for e in range(n):
        total[comp[e]] += ratio[e]
        if not seen_r[row[e]]:
            seen_r[row[e]] = True
            rows_in[comp[e]] += 1
        if not seen_c[col[e]]:
            seen_c[col[e]] = True
            cols_in[comp[e]] += 1
    size = np.zeros(n_comp, dtype=np.int64)
    for e in range(n):
        k = comp[e]
        if rows_in[k] == 1 or cols_in[k] == 1:
            beta[e] = ratio[e] / (1.0 + total[k])
        else:
            size[k] += 1
    for k in range(n_comp):
        if size[k] == 0:
            continue
        idx = np.empty(size[k], dtype=np.int64)
        q = 0
        for e in range(n):
            if comp[e] == k:
                idx[q] = e
                q += 1
        r_idx, n_r = _local_ids(row[idx])
        c_idx, n_c = _local_ids(col[idx])
        rat = ratio[idx]
        if q <= small_pairs:
            out = _exact(r_idx, c_idx, rat, n_r, n_c, 1 << 62)
        else:
            out = np.empty(0)
            if n_r <= max_exact and n_c <= max_exact:
                out = _exact(r_idx, c_idx, rat, n_r, n_c, max_events)
            if out.shape[0] == 0:
                out = _lbp(r_idx, c_idx, rat, n_r, n_c, 200, 1e-10)
        for i in range(q):
            beta[idx[i]] = out[i]
    return beta


@numba.njit(**_JIT)
def associate(
    z, R, size, is_pose, reporter, active, weight, x, P, track_size,
    n_part, gate, log_size_gate, p_detect, p_gate, clutter_density, max_exact, match_beta,
    small_pairs,
):  # pragma: no cover - compiled  # fmt: skip
    """``GlobalFusion.associate`` (conclave_env/defense/fusion.py) with tracks: gating, the
    likelihood ratios and the JPDA marginals -> (track (H,), meas (H,), beta, match, gated)."""
    n_t, n_m = x.shape[0], z.shape[0]
    ok_t = np.empty(n_t * n_m, dtype=np.int64)
    ok_m = np.empty(n_t * n_m, dtype=np.int64)
    ok_r = np.empty(n_t * n_m)
    n_h = 0
    denom = clutter_density * (1 - p_detect * p_gate)
    for t in range(n_t):
        for m in range(n_m):
            if not active[m]:
                continue
            w = weight[reporter[m]]
            a = z[m, 0] - x[t, 0]
            b = z[m, 1] - x[t, 1]
            p = P[t, 0, 0] + R[m, 0, 0] * w
            q = P[t, 0, 1] + R[m, 0, 1] * w
            r = P[t, 1, 1] + R[m, 1, 1] * w
            det = p * r - q * q
            d2 = (r * a * a - 2 * q * a * b + p * b * b) / det
            if not d2 <= gate:
                continue
            if not is_pose[m]:
                if not abs(math.log(size[m, 0] / track_size[t, 0])) <= log_size_gate:
                    continue
                if not abs(math.log(size[m, 1] / track_size[t, 1])) <= log_size_gate:
                    continue
            lik = math.exp(-0.5 * d2) / (2 * np.pi * math.sqrt(det))
            ok_t[n_h] = t
            ok_m[n_h] = m
            ok_r[n_h] = p_detect * lik / denom
            n_h += 1
    t_h, m_h, ratio = ok_t[:n_h].copy(), ok_m[:n_h].copy(), ok_r[:n_h].copy()
    rows = np.empty(n_h, dtype=np.int64)
    for h in range(n_h):
        rows[h] = reporter[m_h[h]] * n_t + t_h[h]
    beta = marginals(rows, m_h, ratio, n_part * n_t, n_m, max_exact, 20000, small_pairs)
    match = np.full(n_m, -1, dtype=np.int64)
    gated = np.zeros(n_m, dtype=np.bool_)
    for h in range(n_h):
        if beta[h] > match_beta:
            match[m_h[h]] = t_h[h]
        gated[m_h[h]] = True
    return t_h, m_h, beta, match, gated


@numba.njit(**_JIT)
def fusion_update(x, P, track, reporter, beta, z, R, wm, wc, scale, n_part):
    # pragma: no cover - compiled
    """``GlobalFusion._update``: the UKF update of every kept hypothesis, then the PDA merge
    and the information-form combination (``ukf_hypotheses`` then ``pda_information``)."""
    xp, Pp = ukf_hypotheses(x, P, track, z, R, wm, wc, scale)
    return pda_information(x, P, track, reporter, beta, xp, Pp, n_part)


@numba.njit(**_JIT)
def birth(z, R, reporter, velocity, size, heading, is_pose, cand, n_part, gate):
    # pragma: no cover - compiled
    """``GlobalFusion.birth``'s new tracks from ungated candidates ``cand`` (K,): clusters of
    candidates of different reporters gating with each other, numbered by their first
    candidate; one member per (cluster, reporter), the first. Returns (members' measurement
    indices, their cluster, mean position and velocity (C, 4), box sizes (C, 2), headings)."""
    n = cand.shape[0]
    parent = np.arange(n)
    for i in range(n):
        mi = cand[i]
        for j in range(i + 1, n):
            mj = cand[j]
            if reporter[mi] == reporter[mj]:
                continue
            a = z[mi, 0] - z[mj, 0]
            b = z[mi, 1] - z[mj, 1]
            p = R[mi, 0, 0] + R[mj, 0, 0]
            q = R[mi, 0, 1] + R[mj, 0, 1]
            r = R[mi, 1, 1] + R[mj, 1, 1]
            d2 = (r * a * a - 2 * q * a * b + p * b * b) / (p * r - q * q)
            if d2 <= gate:
                # the same test the other way round (z_j - z_i) gives the same d2: symmetric
                ra, rb = _find(parent, i), _find(parent, j)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    label = np.full(n, -1, dtype=np.int64)
    number = np.full(n, -1, dtype=np.int64)
    n_new = 0
    for i in range(n):
        root = _find(parent, i)
        if number[root] < 0:
            number[root] = n_new
            n_new += 1
        label[i] = number[root]
    taken = np.zeros((n_new, n_part), dtype=np.bool_)
    members = np.empty(n, dtype=np.int64)
    lab = np.empty(n, dtype=np.int64)
    k = 0
    for i in range(n):
        rep = reporter[cand[i]]
        if taken[label[i], rep]:
            continue
        taken[label[i], rep] = True
        members[k] = cand[i]
        lab[k] = label[i]
        k += 1
    members, lab = members[:k].copy(), lab[:k].copy()
    cnt = np.zeros(n_new)
    n_real = np.zeros(n_new)
    xs = np.zeros((n_new, 4))
    size_sum = np.zeros((n_new, 2))
    first = np.full(n_new, -1, dtype=np.int64)
    ang = np.zeros((n_new, 2))
    for q in range(k):
        m, c = members[q], lab[q]
        cnt[c] += 1.0
        xs[c, 0] += z[m, 0]
        xs[c, 1] += z[m, 1]
        xs[c, 2] += velocity[m, 0]
        xs[c, 3] += velocity[m, 1]
        if first[c] < 0:
            first[c] = m
        if not is_pose[m]:
            n_real[c] += 1.0
            size_sum[c, 0] += size[m, 0]
            size_sum[c, 1] += size[m, 1]
        ang[c, 0] += math.cos(heading[m])
        ang[c, 1] += math.sin(heading[m])
    sizes = np.empty((n_new, 2))
    head = np.empty(n_new)
    for c in range(n_new):
        for i in range(4):
            xs[c, i] = xs[c, i] / cnt[c]
        for i in range(2):
            if n_real[c] > 0:
                sizes[c, i] = size_sum[c, i] / max(n_real[c], 1.0)
            else:
                sizes[c, i] = size[first[c], i]
        head[c] = math.atan2(ang[c, 1], ang[c, 0])
    return members, lab, xs, sizes, head


# --------------------------------------------------------------------------- minimums
@numba.njit(**_JIT)
def _oriented(sa, sc, theta):  # pragma: no cover - compiled
    """``oriented_covariance`` of one (sigma_along, sigma_cross, theta): (c00, c01, c11)."""
    c, s = math.cos(theta), math.sin(theta)
    a, b = sa**2, sc**2
    cc, ss = c * c, s * s
    return cc * a + ss * b, (c * s) * (a - b), ss * a + cc * b


@numba.njit(**_JIT)
def _gen_eigs(a00, a01, a10, a11, b00, b01, b10, b11):  # pragma: no cover - compiled
    """``minimums._generalized_eigs`` of one pair of 2x2 matrices: (low, high)."""
    inv_det = 1.0 / (b00 * b11 - b01 * b10)
    i00, i01, i10, i11 = b11 * inv_det, -b01 * inv_det, -b10 * inv_det, b00 * inv_det
    m00 = i00 * a00 + i01 * a10
    m01 = i00 * a01 + i01 * a11
    m10 = i10 * a00 + i11 * a10
    m11 = i10 * a01 + i11 * a11
    tr = m00 + m11
    det = m00 * m11 - m01 * m10
    root = math.sqrt(max(tr * tr - 4 * det, 0.0))
    return 0.5 * (tr - root), 0.5 * (tr + root)


@numba.njit(**_JIT)
def minimums(
    z, R, reporter, is_pose, velocity, speed, pose, present, pose_cov,
    owner, b_d, x_d, b_r, x_r, range_m, frames, loc, registry_ok, max_range,
    round_s, tolerance, ceiling_tolerance, ceiling_min_tracks, use_floor,
):  # pragma: no cover - compiled  # fmt: skip
    """``AccuracyFloor.check`` (conclave_env/defense/minimums.py) with the round's localization
    floor (P, 2, 2) and track floor (M, 2, 2) it computes: (why (P,), loc floor, track floor)."""
    n_p, n_m, n_s = present.shape[0], z.shape[0], owner.shape[0]
    loc_floor = np.empty((n_p, 2, 2))
    why = np.zeros(n_p, dtype=np.int64)
    high = np.zeros(n_p, dtype=np.bool_)
    bad = np.zeros(n_p, dtype=np.bool_)
    for p in range(n_p):
        v = abs(speed[p])
        heading = pose[p, 2] if present[p] else 0.0
        c00, c01, c11 = _oriented(loc[p, 0] + loc[p, 1] * v, loc[p, 2] + loc[p, 3] * v, heading)
        loc_floor[p, 0, 0], loc_floor[p, 0, 1] = c00, c01
        loc_floor[p, 1, 0], loc_floor[p, 1, 1] = c01, c11
        low, hi = _gen_eigs(
            pose_cov[p, 0, 0], pose_cov[p, 0, 1], pose_cov[p, 1, 0], pose_cov[p, 1, 1],
            c00, c01, c01, c11,
        )  # fmt: skip
        high[p] = present[p] and hi > ceiling_tolerance
        bad[p] = present[p] and low < tolerance
    least = np.full(n_p, np.inf)
    n_checked = np.zeros(n_p, dtype=np.int64)
    floor = np.empty((n_m, 2, 2))
    for i in range(n_m):
        rep = reporter[i]
        rx, ry = z[i, 0] - pose[rep, 0], z[i, 1] - pose[rep, 1]
        closing = math.hypot(velocity[i, 0], velocity[i, 1]) + abs(speed[rep])
        now = math.hypot(rx, ry)
        theta = math.atan2(ry, rx)
        dist = max(now - closing * round_s, 0.0)
        # the floor: the information sum of every own sensor's frames at the closest distance
        f00 = f01 = f10 = f11 = 0.0
        for s in range(n_s):
            c00, c01, c11 = _oriented(
                1 / (b_d[s] + x_d[s] * dist), 1 / (b_r[s] + x_r[s] * dist), theta
            )
            k = frames[s] * (owner[s] == rep)
            if s == 0:
                f00, f01, f10, f11 = c00 * k, c01 * k, c01 * k, c11 * k
            else:
                f00 += c00 * k
                f01 += c01 * k
                f10 += c01 * k
                f11 += c11 * k
        inv_det = 1.0 / (f00 * f11 - f01 * f10)
        floor[i, 0, 0] = f11 * inv_det + loc_floor[rep, 0, 0]
        floor[i, 0, 1] = -f01 * inv_det + loc_floor[rep, 0, 1]
        floor[i, 1, 0] = -f10 * inv_det + loc_floor[rep, 1, 0]
        floor[i, 1, 1] = f00 * inv_det + loc_floor[rep, 1, 1]
        if is_pose[i]:
            continue
        # the ceiling: one frame of the least accurate own sensor reaching the track, farthest
        far = now + closing * round_s
        worst = -np.inf
        w00 = w01 = w11 = 0.0
        for s in range(n_s):
            if owner[s] != rep or not range_m[s] >= now:
                continue
            c00, c01, c11 = _oriented(b_d[s] + x_d[s] * far, b_r[s] + x_r[s] * far, theta)
            if c00 + c11 > worst:
                worst = c00 + c11
                w00, w01, w11 = c00, c01, c11
        if worst > -np.inf:
            e00 = w00 + loc_floor[rep, 0, 0]
            e01 = w01 + loc_floor[rep, 0, 1]
            e10 = w01 + loc_floor[rep, 1, 0]
            e11 = w11 + loc_floor[rep, 1, 1]
            if math.isfinite(e00):
                _, ratio = _gen_eigs(R[i, 0, 0], R[i, 0, 1], R[i, 1, 0], R[i, 1, 1],
                                     e00, e01, e10, e11)  # fmt: skip
                least[rep] = min(least[rep], ratio)
                n_checked[rep] += 1
        if use_floor and dist <= max_range[rep]:
            low, _ = _gen_eigs(
                R[i, 0, 0], R[i, 0, 1], R[i, 1, 0], R[i, 1, 1],
                floor[i, 0, 0], floor[i, 0, 1], floor[i, 1, 0], floor[i, 1, 1],
            )  # fmt: skip
            if low < tolerance:
                bad[rep] = True
    for p in range(n_p):
        if n_checked[p] >= ceiling_min_tracks and least[p] > ceiling_tolerance:
            high[p] = True
        if high[p]:
            why[p] = 2  # ABOVE_CEILING
        elif use_floor and bad[p]:
            why[p] = 3  # BELOW_FLOOR
        if not registry_ok[p] and present[p]:
            why[p] = 1  # REGISTRY
        if not present[p]:
            why[p] = 0
    return why, loc_floor, floor


def warm_up() -> bool:
    """Compile (or load from the cache) every kernel on tiny inputs; whether any compiled."""
    f8, i8 = np.float64, np.int64
    eye = np.eye(4)
    local_kf(
        np.zeros((2, 1, 2)), np.broadcast_to(np.eye(2), (2, 1, 2, 2)).copy(),
        np.ones((2, 1), dtype=bool), 0.2, eye.copy(), 100.0,
    )  # fmt: skip
    visible_fraction(
        np.zeros((1, 2)), np.ones((2, 2)), np.ones(2), np.ones(2), np.zeros(2),
        np.ones(2, dtype=bool), np.full(1, -1, dtype=i8), 8, 1e-9,
    )  # fmt: skip
    P = np.broadcast_to(eye, (1, 4, 4)).copy()
    R = np.broadcast_to(np.eye(2), (1, 2, 2)).copy()
    wm = np.full(9, 0.125, dtype=f8)
    ukf_hypotheses(np.zeros((1, 4)), P, np.zeros(1, i8), np.zeros((1, 2)), R, wm, wm, 4.0)
    pda_information(np.zeros((1, 4)), P, np.zeros(1, i8), np.zeros(1, i8), np.full(1, 0.5),
                    np.zeros((1, 4)), P.copy(), 1)  # fmt: skip
    f1, b1, i1 = np.ones(1), np.ones(1, dtype=bool), np.zeros(1, i8)
    minimums(
        np.ones((1, 2)), R, i1, ~b1, np.zeros((1, 2)), f1, np.zeros((1, 3)), b1, R.copy(),
        i1, f1, f1, f1, f1, f1, f1, np.ones((1, 4)), b1, f1, 1.0, 0.9, 2.0, 3, True,
    )  # fmt: skip
    b2 = np.ones(2, dtype=bool)
    associate(
        np.zeros((2, 2)), np.broadcast_to(np.eye(2), (2, 2, 2)).copy(), np.ones((2, 2)), ~b2,
        np.zeros(2, i8), b2, np.ones(1), np.zeros((2, 4)), np.broadcast_to(eye, (2, 4, 4)).copy(),
        np.ones((2, 2)), 1, 9.21, 0.69, 0.9, 0.99, 1e-3, 8, 0.5, 12,
    )  # fmt: skip
    fusion_update(np.zeros((1, 4)), P, np.zeros(1, i8), np.zeros(1, i8), np.full(1, 0.5),
                  np.zeros((1, 2)), R, wm, wm, 4.0, 1)  # fmt: skip
    birth(np.zeros((2, 2)), np.broadcast_to(np.eye(2), (2, 2, 2)).copy(), np.arange(2),
          np.zeros((2, 2)), np.ones((2, 2)), np.zeros(2), ~b2, np.arange(2), 2, 9.21)  # fmt: skip
    return any(k.stats.cache_misses.get(sig, 0) > 0 for k in _KERNELS for sig in k.signatures)


_KERNELS = (
    local_kf, visible_fraction, ukf_hypotheses, pda_information, minimums, associate,
    fusion_update, birth,
)  # fmt: skip
