"""Global fusion (Algorithm 2, lines 1-3 and 8): EKF predict, JPDA association, UKF update.

Each reporter is a sensor with its own association problem (each of its measurements belongs to
at most one track, each track gets at most one of its measurements); the problems are solved
against the same predicted tracks, so every reporter's marginals come from one batched gating
and one call to ``association_marginals``. Every gated (track, measurement) hypothesis gets one
batched UKF update; per (track, reporter) the hypotheses are merged by moment matching (PDA,
with the missed-detection hypothesis); the reporters' posteriors are then combined in
information form (each contributes its information gain over the common prior), which equals the
sequential per-reporter UKF update for this linear measurement model when association is
certain. Track birth, confirmation and deletion are documented in docs/trust.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from conclave_env import kernels as kernel_choice
from conclave_env.defense.base import FusedTracks
from conclave_env.defense.jpda import (
    GATE_CHI2_99,
    SMALL_PAIRS,
    association_marginals,
    pair_components,
)
from conclave_env.defense.measurements import Measurements
from conclave_env.defense.ukf import MerweWeights, ekf_predict, ukf_prior, ukf_update_shared


@dataclass(frozen=True)
class FusionParams:
    """Tuning of the global tracker (defaults documented in docs/trust.md)."""

    accel_std: float = 2.0  # m/s^2, white-noise acceleration of the CV model
    p_detect: float = 0.9
    p_gate: float = 0.99
    clutter_density: float = 1e-3  # false reports per m^2
    gate: float = GATE_CHI2_99
    size_ratio_gate: float = 2.0  # box length and width within this factor of the track's
    birth_position_var: float = 1e4  # diffuse prior of a new track (the members dominate)
    birth_velocity_var: float = 1.0  # the reporters' velocities are local-filter estimates
    confirm_rounds: int = 2  # rounds updated and not voted a ghost before confirmation
    max_misses: int = 2  # rounds without a curated measurement before a confirmed track dies
    max_exact: int = 8  # larger JPDA clusters use loopy belief propagation
    match_beta: float = 0.5  # a measurement is "matched" to a track above this marginal


@dataclass
class Association:
    """Gated hypotheses of a round and their JPDA marginals."""

    track: np.ndarray  # (H,) track index
    meas: np.ndarray  # (H,) measurement index
    beta: np.ndarray  # (H,)
    match: np.ndarray  # (M,) matched track (beta > match_beta) or -1
    gated: np.ndarray  # (M,) bool: the measurement gated with at least one track


class GlobalFusion:
    """The fleet's track list and the round's predict / associate / update steps."""

    def __init__(
        self, params: FusionParams | None = None, n_participants: int = 0, kernels: str = "auto"
    ) -> None:
        self.params = params or FusionParams()
        #: "compiled" or "reference" (conclave_env/kernels)
        self.kernels = kernel_choice.resolve(kernels)
        self.n_participants = n_participants
        self.points = MerweWeights()
        self.reset(n_participants)

    def reset(self, n_participants: int) -> None:
        """Forget every track."""
        self.n_participants = n_participants
        self.x = np.zeros((0, 4))
        self.P = np.zeros((0, 4, 4))
        self.size = np.zeros((0, 2))
        self.heading = np.zeros(0)
        self.ids = np.zeros(0, dtype=np.int64)
        self.exist_rounds = np.zeros(0, dtype=np.int64)
        self.misses = np.zeros(0, dtype=np.int64)
        self.confirmed = np.zeros(0, dtype=bool)
        self.new = np.zeros(0, dtype=bool)
        self.time: float | None = None
        self._next_id = 0

    def __len__(self) -> int:
        return int(self.x.shape[0])

    # ------------------------------------------------------------------ predict
    def predict(self, time: float) -> None:
        """EKF predict every track to ``time``."""
        if self.time is not None and len(self) and time > self.time:
            self.x, self.P = ekf_predict(self.x, self.P, time - self.time, self.params.accel_std)
        self.time = time
        self.new = np.zeros(len(self), dtype=bool)

    # ------------------------------------------------------------------ associate
    def associate(self, meas: Measurements, weight: np.ndarray, active: np.ndarray) -> Association:
        """Gate and JPDA-associate the ``active`` measurements; R is scaled by ``weight``."""
        pr = self.params
        n_t, n_m = len(self), len(meas)
        m_idx = active.nonzero()[0]
        if n_t == 0 or m_idx.size == 0:
            return Association(
                np.zeros(0, int),
                np.zeros(0, int),
                np.zeros(0),
                np.full(n_m, -1),
                np.zeros(n_m, dtype=bool),
            )
        kern = kernel_choice.kernels() if self.kernels == "compiled" else None
        if kern is not None:
            c = np.ascontiguousarray
            return Association(
                *kern.associate(
                    c(meas.z, dtype=float),
                    c(meas.R, dtype=float),
                    c(meas.size, dtype=float),
                    c(meas.is_pose, dtype=bool),
                    c(meas.reporter, dtype=np.int64),
                    c(active, dtype=bool),
                    c(weight, dtype=float),
                    c(self.x, dtype=float),
                    c(self.P, dtype=float),
                    c(self.size, dtype=float),
                    int(self.n_participants),
                    float(pr.gate),
                    float(np.log(pr.size_ratio_gate)),
                    float(pr.p_detect),
                    float(pr.p_gate),
                    float(pr.clutter_density),
                    int(pr.max_exact),
                    float(pr.match_beta),
                    SMALL_PAIRS,
                )
            )
        R = meas.R[m_idx] * weight[meas.reporter[m_idx], None, None]
        # (T, A) innovations and their covariances P + R, element by element
        z, x, P = meas.z[m_idx], self.x, self.P
        a = z[None, :, 0] - x[:, None, 0]
        b = z[None, :, 1] - x[:, None, 1]
        p = P[:, None, 0, 0] + R[None, :, 0, 0]
        q = P[:, None, 0, 1] + R[None, :, 0, 1]
        r = P[:, None, 1, 1] + R[None, :, 1, 1]
        det = p * r - q * q
        d2 = (r * a * a - 2 * q * a * b + p * b * b) / det  # as mahalanobis2_det
        ratio_l = np.abs(np.log(meas.size[m_idx][None] / self.size[:, None]))  # (T, A, 2)
        size_ok = (ratio_l <= np.log(pr.size_ratio_gate)).all(-1) | meas.is_pose[m_idx][None]
        ok = (d2 <= pr.gate) & size_ok
        t_h, a_h = np.nonzero(ok)
        lik = np.exp(-0.5 * d2[t_h, a_h]) / (2 * np.pi * np.sqrt(det[t_h, a_h]))
        ratio = pr.p_detect * lik / (pr.clutter_density * (1 - pr.p_detect * pr.p_gate))
        m_h = m_idx[a_h]
        rows = meas.reporter[m_h] * n_t + t_h
        beta = association_marginals(
            rows, m_h, ratio, self.n_participants * n_t, n_m, max_exact=pr.max_exact
        )
        match = np.full(n_m, -1)
        sel = beta > pr.match_beta
        match[m_h[sel]] = t_h[sel]
        gated = np.zeros(n_m, dtype=bool)
        gated[m_h] = True
        return Association(t_h, m_h, beta, match, gated)

    # ------------------------------------------------------------------ birth
    def birth(self, meas: Measurements, assoc: Association, active: np.ndarray) -> Association:
        """New tentative tracks from active measurements that gated with no track.

        Ungated measurements of different reporters that gate with each other form one new
        track (connected components); its prior is their mean with a diffuse covariance, and its
        members join the association with marginal 1 (one member per reporter).
        """
        pr = self.params
        cand = (active & ~assoc.gated).nonzero()[0]
        if cand.size == 0:
            return assoc
        kern = kernel_choice.kernels() if self.kernels == "compiled" else None
        if kern is not None:
            c = np.ascontiguousarray
            mi, lab, x, size, heading = kern.birth(
                c(meas.z, dtype=float),
                c(meas.R, dtype=float),
                c(meas.reporter, dtype=np.int64),
                c(meas.velocity, dtype=float),
                c(meas.size, dtype=float),
                c(meas.heading, dtype=float),
                c(meas.is_pose, dtype=bool),
                c(cand, dtype=np.int64),
                int(self.n_participants),
                float(pr.gate),
            )
            P = np.zeros((x.shape[0], 4, 4))
            P[:, 0, 0] = P[:, 1, 1] = pr.birth_position_var
            P[:, 2, 2] = P[:, 3, 3] = pr.birth_velocity_var
            return self._born(assoc, mi, lab, x, P, size, heading)
        z, R, rep = meas.z[cand], meas.R[cand], meas.reporter[cand]
        d2, _ = mahalanobis2_det(z[:, None] - z[None, :], R[:, None] + R[None, :])
        link = (d2 <= pr.gate) & ((rep[:, None] != rep[None, :]) | np.eye(cand.size, dtype=bool))
        a, b = np.nonzero(link)
        edge_label = pair_components(a, b)
        label = np.empty(cand.size, dtype=np.int64)
        label[a[a == b]] = edge_label[a == b]
        # one member per (cluster, reporter): the first in order (what np.unique's
        # return_index gives: a stable sort, then each run's first)
        key = label * (self.n_participants + 1) + rep
        perm = key.argsort(kind="stable")
        sk = key[perm]
        run = np.empty(sk.size, dtype=bool)
        run[:1] = True
        run[1:] = sk[1:] != sk[:-1]
        members = np.sort(perm[run])
        lab = label[members]
        uniq, lab = _unique_inverse(lab, int(label.max()) + 1)
        n_new = uniq.size
        cnt = np.bincount(lab, minlength=n_new).astype(float)

        def mean(v: np.ndarray) -> np.ndarray:
            out = np.zeros((n_new,) + v.shape[1:])
            np.add.at(out, lab, v)
            return out / cnt.reshape((-1,) + (1,) * (v.ndim - 1))

        mi = cand[members]
        x = np.concatenate([mean(meas.z[mi]), mean(meas.velocity[mi])], axis=1)
        real = ~meas.is_pose[mi]
        n_real = np.bincount(lab, weights=real.astype(float), minlength=n_new)
        size_sum = np.zeros((n_new, 2))
        np.add.at(size_sum, lab[real], meas.size[mi][real])
        size = np.where(
            n_real[:, None] > 0,
            size_sum / np.maximum(n_real, 1)[:, None],
            meas.size[mi][_first_index(lab, n_new)],
        )
        ang = np.zeros((n_new, 2))
        np.add.at(ang, lab, np.column_stack([np.cos(meas.heading[mi]), np.sin(meas.heading[mi])]))
        P = np.zeros((n_new, 4, 4))
        P[:, 0, 0] = P[:, 1, 1] = pr.birth_position_var
        P[:, 2, 2] = P[:, 3, 3] = pr.birth_velocity_var
        return self._born(assoc, mi, lab, x, P, size, np.arctan2(ang[:, 1], ang[:, 0]))

    def _born(self, assoc, mi, lab, x, P, size, heading) -> Association:
        """Append the new tracks; their members ``mi`` (cluster ``lab``) join the association."""
        first_new = len(self)
        self._append(x, P, size, heading)
        new_t = first_new + lab
        match = assoc.match.copy()
        match[mi] = new_t
        gated = assoc.gated.copy()
        gated[mi] = True
        return Association(
            np.concatenate([assoc.track, new_t]),
            np.concatenate([assoc.meas, mi]),
            np.concatenate([assoc.beta, np.ones(mi.size)]),
            match,
            gated,
        )

    def _append(self, x, P, size, heading) -> None:
        n = x.shape[0]
        self.x = np.concatenate([self.x, x])
        self.P = np.concatenate([self.P, P])
        self.size = np.concatenate([self.size, size])
        self.heading = np.concatenate([self.heading, heading])
        self.ids = np.concatenate([self.ids, self._next_id + np.arange(n)])
        self._next_id += n
        self.exist_rounds = np.concatenate([self.exist_rounds, np.zeros(n, dtype=np.int64)])
        self.misses = np.concatenate([self.misses, np.zeros(n, dtype=np.int64)])
        self.confirmed = np.concatenate([self.confirmed, np.zeros(n, dtype=bool)])
        self.new = np.concatenate([self.new, np.ones(n, dtype=bool)])

    # ------------------------------------------------------------------ update
    def update(
        self, meas: Measurements, assoc: Association, weight: np.ndarray, include: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Posterior (x, P) of every track from the ``include``d measurements (not committed).

        The same call twice in a round (same association, prior, weights and curated set: the
        final update of Algorithm 2 when scoring changed nothing that matters) is served from
        a cache.
        """
        key = (weight.tobytes(), include.tobytes())
        cached = getattr(self, "_last_update", None)
        # by identity of the association and the prior (objects, not ids: a deep copy of the
        # fusion copies them consistently, while ids of freed objects may be reused)
        if cached is not None and cached[0] is assoc and cached[1] is self.P and cached[2] == key:
            return cached[3][0].copy(), cached[3][1].copy()
        result = self._update(meas, assoc, weight, include)
        self._last_update = (assoc, self.P, key, result)
        return result[0].copy(), result[1].copy()

    def _update(
        self, meas: Measurements, assoc: Association, weight: np.ndarray, include: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        n_t = len(self)
        keep = include[assoc.meas] & (assoc.beta > 1e-9)
        t, m, b = assoc.track[keep], assoc.meas[keep], assoc.beta[keep]
        if t.size == 0:
            return self.x.copy(), self.P.copy()
        kern = kernel_choice.kernels() if self.kernels == "compiled" else None
        if kern is not None:  # every kept hypothesis's UKF update, the merge, the combination
            c = np.ascontiguousarray
            wm, wc = self.points._weights
            return kern.fusion_update(
                c(self.x, dtype=float),
                c(self.P, dtype=float),
                c(t, dtype=np.int64),
                c(meas.reporter[m], dtype=np.int64),
                c(b, dtype=float),
                c(meas.z[m], dtype=float),
                c(meas.R[m] * weight[meas.reporter[m], None, None], dtype=float),
                wm,
                wc,
                float(self.points.n + self.points.lam),
                int(self.n_participants),
            )
        xp, Pp = self._hypotheses(meas, assoc, weight, keep.nonzero()[0])
        # PDA merge per (track, reporter) group
        g_key = t * self.n_participants + meas.reporter[m]
        g_uniq, g = _unique_inverse(g_key, n_t * self.n_participants)
        n_g = g_uniq.size
        g_track = g_uniq // self.n_participants
        b0 = (1.0 - np.bincount(g, weights=b, minlength=n_g)).clip(0.0, 1.0)
        xg = b0[:, None] * self.x[g_track]
        np.add.at(xg, g, b[:, None] * xp)
        d0 = self.x[g_track] - xg
        Pg = b0[:, None, None] * (self.P[g_track] + d0[:, :, None] * d0[:, None, :])
        dp = xp - xg[g]
        np.add.at(Pg, g, b[:, None, None] * (Pp + dp[:, :, None] * dp[:, None, :]))
        # information-form combination of the reporters' gains over the common prior
        Y0 = self._prior_information()
        Yg = _sym_inv(Pg)
        n_hyp = np.bincount(g, minlength=n_g)
        gain = _psd(Yg - Y0[g_track], (n_hyp > 1) | (b0 > 0.1))
        ygain = np.einsum("gij,gj->gi", Yg, xg)
        ygain -= np.einsum("gij,gj->gi", Y0[g_track], self.x[g_track])
        Y = Y0.copy()
        np.add.at(Y, g_track, gain)
        y = np.einsum("tij,tj->ti", Y0, self.x)
        np.add.at(y, g_track, ygain)
        P_new = _sym_inv(Y)
        x_new = np.einsum("tij,tj->ti", P_new, y)
        untouched = np.bincount(g_track, minlength=n_t) == 0
        x_new[untouched], P_new[untouched] = self.x[untouched], self.P[untouched]
        return x_new, P_new

    def _hypotheses(
        self, meas: Measurements, assoc: Association, weight: np.ndarray, h: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """UKF posterior of hypotheses ``h``, reusing this round's earlier results that had
        the same prior and the same covariance weight (the final update after the preliminary).
        """
        cache = getattr(self, "_hyp", None)
        w = weight[meas.reporter[assoc.meas[h]]]
        if cache is None or cache[0] is not assoc or cache[1] is not self.P:
            n_h = assoc.meas.size
            cache = (
                assoc,
                self.P,
                np.full(n_h, np.nan),
                np.zeros((n_h, 4)),
                np.zeros((n_h, 4, 4)),
                [None],
            )
            self._hyp = cache
        _, _, w_done, xs, Ps, prior = cache
        todo = h[w_done[h] != w]
        if todo.size:
            t, m = assoc.track[todo], assoc.meas[todo]
            R = meas.R[m] * weight[meas.reporter[m], None, None]
            kern = kernel_choice.kernels() if self.kernels == "compiled" else None
            if kern is not None:
                pts = self.points
                wm, wc = pts._weights
                xs[todo], Ps[todo] = kern.ukf_hypotheses(
                    np.ascontiguousarray(self.x, dtype=float),
                    np.ascontiguousarray(self.P, dtype=float),
                    np.ascontiguousarray(t, dtype=np.int64),
                    np.ascontiguousarray(meas.z[m], dtype=float),
                    np.ascontiguousarray(R, dtype=float),
                    wm,
                    wc,
                    float(pts.n + pts.lam),
                )
            else:
                if prior[0] is None:  # sigma points once per track and round
                    prior[0] = ukf_prior(self.x, self.P, self.points)
                xs[todo], Ps[todo] = ukf_update_shared(prior[0], t, meas.z[m], R)
            w_done[todo] = weight[meas.reporter[m]]
        return xs[h], Ps[h]

    def _prior_information(self) -> np.ndarray:
        """inv(P) of the current (predicted) tracks, cached until the tracks change."""
        cache = getattr(self, "_y0", None)
        if cache is None or cache[0] is not self.P:
            self._y0 = (self.P, _sym_inv(self.P))
        return self._y0[1]

    # ------------------------------------------------------------------ commit
    def commit(
        self,
        x: np.ndarray,
        P: np.ndarray,
        meas: Measurements,
        assoc: Association,
        include: np.ndarray,
        exists: np.ndarray,
        ghost: np.ndarray,
    ) -> np.ndarray:
        """Store the posterior, update boxes and track management; returns the output mask.

        A track is output when it was updated this round by a curated measurement, was not voted
        a ghost, and is confirmed (updated and not a ghost in ``confirm_rounds`` rounds) or voted
        existing this round. Tracks are then deleted per docs/trust.md.
        """
        pr = self.params
        n_t = len(self)
        self.x, self.P = x, P
        m = ((assoc.match >= 0) & include).nonzero()[0]
        t = assoc.match[m]
        hit = np.bincount(t, minlength=n_t) > 0
        # boxes: mean of matched real boxes, heading by circular mean
        real = ~meas.is_pose[m]
        cnt = np.bincount(t[real], minlength=n_t).astype(float)
        s_sum = np.zeros((n_t, 2))
        np.add.at(s_sum, t[real], meas.size[m][real])
        upd = cnt > 0
        self.size[upd] = s_sum[upd] / cnt[upd, None]
        ang = np.zeros((n_t, 2))
        np.add.at(ang, t, np.column_stack([np.cos(meas.heading[m]), np.sin(meas.heading[m])]))
        self.heading = np.where(hit, np.arctan2(ang[:, 1], ang[:, 0]), self.heading)
        self.exist_rounds = self.exist_rounds + (hit & ~ghost)
        self.confirmed = self.confirmed | (self.exist_rounds >= pr.confirm_rounds)
        self.misses = np.where(hit, 0, self.misses + 1)
        output = hit & ~ghost & (self.confirmed | exists)
        return output

    def fused(self, output: np.ndarray) -> FusedTracks:
        """The output tracks as FusedTracks."""
        return FusedTracks(
            self.x[output, 0:2].copy(), self.P[output, 0:2, 0:2].copy(), self.x[output, 2:4].copy()
        )

    def prune(self) -> None:
        """Delete dead tracks (after the round's outcome has been read)."""
        limit = np.where(self.confirmed, self.params.max_misses, 1)
        alive = self.misses < limit
        if alive.all():
            return
        for name in (
            "x",
            "P",
            "size",
            "heading",
            "ids",
            "exist_rounds",
            "misses",
            "confirmed",
            "new",
        ):
            setattr(self, name, getattr(self, name)[alive])


def _unique_inverse(key: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(key, return_inverse=True)`` for keys in ``[0, n_keys)``, without sorting."""
    present = np.zeros(n_keys, dtype=bool)
    present[key] = True
    return present.nonzero()[0], (present.cumsum() - 1)[key]


def _first_index(lab: np.ndarray, n: int) -> np.ndarray:
    """Index of the first occurrence of each of the values ``0..n-1`` (all present) in ``lab``:
    ``np.unique(lab, return_index=True)[1]``."""
    first = np.full(n, lab.size)
    np.minimum.at(first, lab, np.arange(lab.size))
    return first


try:  # np.linalg.inv's own kernel, called as np.linalg.inv calls it, without its checks
    from numpy.linalg import _umath_linalg

    _INV = _umath_linalg.inv
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _INV = None


def _singular(err: str, flag: int) -> None:
    raise np.linalg.LinAlgError("Singular matrix")


def _inv(a: np.ndarray) -> np.ndarray:
    """``np.linalg.inv`` of a float64 stack of square matrices (the same kernel, the same
    errors: LinAlgError on a singular matrix)."""
    if _INV is None or a.dtype != np.float64 or a.ndim < 2:  # pragma: no cover
        return np.linalg.inv(a)
    with np.errstate(
        call=_singular, invalid="call", over="ignore", divide="ignore", under="ignore"
    ):
        return _INV(a, signature="d->d")


def _sym_inv(a: np.ndarray) -> np.ndarray:
    inv = _inv(a)
    return 0.5 * (inv + inv.swapaxes(-1, -2))


def _psd(a: np.ndarray, check: np.ndarray) -> np.ndarray:
    """Information gains made positive semi-definite (eigenvalues clamped at 0).

    A single gated hypothesis with missed-detection share beta0 <= 1 / 9.21 keeps the merged
    covariance below the prior (the spread term is at most 9.21 beta0 of the update's
    reduction), so its gain is PSD; only the ``check``ed groups need the clamp.
    """
    a = 0.5 * (a + a.swapaxes(-1, -2))
    idx = check.nonzero()[0]
    if idx.size:
        w, v = np.linalg.eigh(a[idx])
        a[idx] = np.einsum("gij,gj,gkj->gik", v, np.maximum(w, 0.0), v)
    return a


def mahalanobis2_det(nu: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(nu' S^-1 nu, det S) for stacks of 2-vectors and 2x2 SPD matrices, elementwise."""
    p, q, r = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
    a, b = nu[..., 0], nu[..., 1]
    det = p * r - q * q
    return (r * a * a - 2 * q * a * b + p * b * b) / det, det
