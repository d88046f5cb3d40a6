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


def warm_up() -> int:
    """Compile (or load from the cache) every kernel on tiny inputs; the number compiled."""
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
    return sum(k.stats.cache_misses.get(sig, 0) > 0 for k in _KERNELS for sig in k.signatures)


_KERNELS = (local_kf, visible_fraction, ukf_hypotheses, pda_information)
