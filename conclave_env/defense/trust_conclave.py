"""CONClave trust scoring (paper 3.4, Algorithm 2), coupled with the global JPDA/UKF fusion.

Per round: existence voting over the fused tracks (Byzantine-tolerant majority of the
participants that should see each one), removal of reports of non-existent objects (each counts
``rho`` against its reporter), one SDS frame per matched report that passes the rule of three,
one ``rho`` frame per missed detection of a confirmed existing track, minimum-accuracy
enforcement, and the final update with the curated reports and the new scores.

SDS reading (docs/trust.md): ``SDS = sqrt(nu' S^-1 nu) / sqrt(pi / 2)`` with ``nu`` the report's
offset from the fusion of the *other* matched reporters' reports of the track this round and
``S`` the report's claimed covariance plus that fusion's covariance. For a calibrated honest
reporter ``nu' S^-1 nu`` is chi-square with 2 dof, so ``sqrt`` of it is Rayleigh with mean
``sqrt(pi / 2)``: the SDS averages exactly 1. It is the paper's "distance over expected distance"
in consistent units.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from conclave_env.config import LocalizationModel
from conclave_env.defense.base import ParticipantInfo
from conclave_env.defense.fusion import FusionParams
from conclave_env.defense.measurements import Measurements
from conclave_env.defense.minimums import OK, REASONS, AccuracyFloor
from conclave_env.defense.online_flag import OnlineFlag, median
from conclave_env.defense.trust_base import FusionTrustStage, RoundState, ScoreBuffer
from conclave_env.sensing.covariance import inv2

#: mean of sqrt(chi-square, 2 dof): the expected normalised distance of a calibrated report
RAYLEIGH_MEAN = float(np.sqrt(np.pi / 2))
#: SDS readings (docs/trust.md): "distance" (default), "nees", "authors" (paper-literal)
SDS_READINGS = ("nees", "distance", "authors")


def sigma_radius(cov: np.ndarray, axis: int) -> np.ndarray:
    """Radius of the 1-sigma ellipse of 2x2 covariances along x (axis 0) or y (axis 1)."""
    return 1.0 / np.sqrt(inv2(cov)[..., axis, axis])


def hypot_sigma(cov: np.ndarray) -> np.ndarray:
    """Hypotenuse of the 1-sigma radii of 2x2 covariances: sqrt(trace)."""
    return np.sqrt(cov[..., 0, 0] + cov[..., 1, 1])


class ConclaveTrust(FusionTrustStage):
    """CONClave's trust stage. Scores are buffer means of SDS frames: higher = worse, ~1 honest.

    Args:
        buffer: frames in each participant's revolving buffer (200).
        min_frames: a score exists once more than this many frames are in (100).
        rho: the frame a missed detection or a ghost report adds (3x the expected SDS of a
            reporter at its own accuracy, i.e. 3.0).
        sds_max: a participant whose score is at least ``sds_max`` x the fleet median is left
            out of the fusion (observations and own position).
        weight_from: below this normalised score the fusion weight is 1 (the honest spread);
            above it the reported covariances are multiplied by the normalised score.
        flag_ratio: the online change detector: flagged at this x its own score 60 rounds ago.
        min_reporters: rule of three, reporters matched to a track for a frame to count.
        accuracy_ratio: rule of three, the fused track must be this many times as accurate as
            the reporter.
        accuracy_on: "variance" (default) compares the squared hypotenuses of the 1-sigma radii
            (trace of the covariances: accuracy as information, so three equal reporters are
            "three times as accurate" as one); "sigma" compares the hypotenuses themselves, the
            literal reading, under which a frame needs about nine equally accurate co-observers
            (docs/trust.md).
        min_voters: a track's existence is decided only with at least this many voters.
        localization: registered localization model per participant kind ("cav", "cis").
        round_s, min_accuracy_tolerance, min_range_m, min_fov_deg: see ``AccuracyFloor``.
    """

    name = "conclave"

    def __init__(
        self,
        buffer: int = 200,
        min_frames: int = 100,
        rho: float = 3.0,
        sds_max: float = 1.2,
        weight_from: float = 1.1,
        flag_ratio: float = 1.2,
        min_reporters: int = 3,
        accuracy_ratio: float = 3.0,
        accuracy_on: str = "variance",
        sds: str = "distance",
        under_reporter_scored: bool = True,
        min_voters: int = 3,
        localization: Mapping[str, LocalizationModel] | None = None,
        round_s: float = 1.0,
        min_accuracy_tolerance: float = 0.9,
        min_range_m: float = 10.0,
        min_fov_deg: float = 60.0,
        ceiling_tolerance: float = 2.0,
        floor: bool = True,
        fusion: FusionParams | None = None,
        min_visibility: float = 0.5,
        n_rays: int = 8,
        warmup_s: float = 25.0,
    ) -> None:
        super().__init__(fusion, min_visibility, n_rays, warmup_s)
        if accuracy_on not in ("variance", "sigma"):
            raise ValueError(f"accuracy_on: 'variance' or 'sigma', got {accuracy_on!r}")
        if sds not in SDS_READINGS:
            raise ValueError(f"sds: must be one of {SDS_READINGS}, got {sds!r}")
        self.accuracy_on, self.sds, self.under_reporter_scored = (
            accuracy_on,
            sds,
            under_reporter_scored,
        )
        self.buffer_size, self.min_frames, self.rho = buffer, min_frames, rho
        self.sds_max, self.flag_ratio, self.weight_from = sds_max, flag_ratio, weight_from
        self.min_reporters, self.accuracy_ratio, self.min_voters = (
            min_reporters,
            accuracy_ratio,
            min_voters,
        )
        self.localization = localization
        self.floor_args = (
            round_s,
            min_accuracy_tolerance,
            min_range_m,
            min_fov_deg,
            ceiling_tolerance,
            floor,
        )

    def _reset_scores(self) -> None:
        self.buffer = ScoreBuffer(len(self.participants), self.buffer_size)
        self._online = OnlineFlag(len(self.participants), True, ratio=self.flag_ratio)
        self.floor = AccuracyFloor(self.participants, self.localization, *self.floor_args)
        self.floor.kernels = self.fusion.kernels
        self.last_sds: np.ndarray = np.zeros(0)  # SDS frames of the last round (diagnostics)

    def reset(self, participants: tuple[ParticipantInfo, ...], rng: np.random.Generator) -> None:
        """Start an episode: empty buffers and tracks."""
        super().reset(participants, rng)

    def fork_shared(self) -> tuple:
        """The base's, and the accuracy floor (built at reset from the registry alone; its one
        cache is keyed by the identity of a round's measurements, so sharing it is safe)."""
        if not hasattr(self, "floor"):  # not reset yet
            return ()
        return super().fork_shared() + (self.floor, self.localization)

    def _excluded(self, meas: Measurements) -> np.ndarray:
        self._why = self.floor.check(meas)
        return self._why != OK

    def _exclusion_reason(self, p: int) -> str:
        return REASONS[int(self._why[p])]

    def _scores(self) -> np.ndarray:
        cache = getattr(self, "_score_cache", None)
        if cache is None or cache[0] is not self.buffer or cache[1] != self.buffer.version:
            b = self.buffer
            self._score_cache = (b, b.version, b.mean(self.min_frames))
        return self._score_cache[2].copy()

    def _normalised(self) -> np.ndarray:
        s = self._scores()
        ok = np.isfinite(s)
        if ok.sum() < 3:
            return np.full(s.shape, np.nan)
        return s / median(s[ok])

    def _weights(self) -> tuple[np.ndarray, np.ndarray]:
        b = self.buffer
        cache = getattr(self, "_weight_cache", None)
        if cache is None or cache[0] is not b or cache[1] != b.version:
            r = self._normalised()
            w = np.where(np.isfinite(r) & (r >= self.weight_from), r, 1.0)
            cache = self._weight_cache = (b, b.version, w, np.isfinite(r) & (r >= self.sds_max))
        return cache[2].copy(), cache[3].copy()

    def _flags(self, scores: np.ndarray) -> np.ndarray:
        return self._online.update(scores)

    def vote(self, st: RoundState) -> tuple[np.ndarray, np.ndarray]:
        """(exists (T,), ghost (T,)): majority of the voters that should see or reported it."""
        voter = (st.meas.present & ~st.excluded)[:, None]
        yes = st.yes & voter
        no = st.see & ~st.yes & voter
        n_yes, n_no = yes.sum(0), no.sum(0)
        decided = (n_yes + n_no) >= self.min_voters
        return decided & (n_yes > n_no), decided & (n_no > n_yes)

    def _score_round(self, st: RoundState):
        meas, assoc = st.meas, st.assoc
        n_p, n_t = st.yes.shape
        exists, ghost = self.vote(st)
        matched = (assoc.match >= 0) & st.active
        m_all = matched.nonzero()[0]
        t_all = assoc.match[m_all]
        ghost_rep = m_all[ghost[t_all]]
        curated = st.active.copy()
        curated[ghost_rep] = False
        # --- SDS frames: matched, curated, existing tracks --------------------------------
        m = m_all[exists[t_all]]
        t = assoc.match[m]
        r = meas.reporter[m]
        w, dropped = self._weights()
        fused_in = ~dropped[r]  # reports that may serve as others' reference
        Rw = meas.R[m] * w[r, None, None]
        Yi = inv2(Rw)
        yi = np.einsum("mij,mj->mi", Yi, meas.z[m])
        Y = np.zeros((n_t, 2, 2))
        y = np.zeros((n_t, 2))
        np.add.at(Y, t[fused_in], Yi[fused_in])
        np.add.at(y, t[fused_in], yi[fused_in])
        n_in = np.bincount(t[fused_in], minlength=n_t)
        n_rep = np.bincount(t, minlength=n_t)
        own = fused_in[:, None, None]
        Y_ref = Y[t] - np.where(own, Yi, 0.0)
        y_ref = y[t] - np.where(own[..., 0], yi, 0.0)
        n_ref = n_in[t] - fused_in
        own_cov = meas.R[m]
        if self.under_reporter_scored:
            # the reporter's accuracy is what its registered sensors give at best, whatever it
            # claims: an under-reporter must not exempt itself from the "3x" test
            floor = self.floor.round_track_floor(meas)[m]
            larger = hypot_sigma(floor) > hypot_sigma(own_cov)
            own_cov = np.where(larger[:, None, None], floor, own_cov)
        own_acc, fused_acc = hypot_sigma(own_cov), hypot_sigma(st.P[t, 0:2, 0:2])
        if self.accuracy_on == "variance":
            own_acc, fused_acc = own_acc**2, fused_acc**2
        accurate = own_acc >= self.accuracy_ratio * fused_acc
        count = (n_rep[t] >= self.min_reporters) & (n_ref >= self.min_reporters - 1) & accurate
        mc, tc, rc = m[count], t[count], r[count]
        P_ref = inv2(Y_ref[count])
        x_ref = np.einsum("mij,mj->mi", P_ref, y_ref[count])
        if self.sds == "authors":
            # the authors' code: ||z - x_hat|| over hypot(r_R) - hypot(r_P), x_hat and P the
            # fused (preliminary) posterior; no frame where the expected distance is not positive
            R, P = meas.R[mc], st.P[tc, 0:2, 0:2]
            e_exp = np.hypot(sigma_radius(R, 0), sigma_radius(R, 1)) - np.hypot(
                sigma_radius(P, 0), sigma_radius(P, 1)
            )
            pos = e_exp > 1e-9
            mc, tc, rc = mc[pos], tc[pos], rc[pos]
            sds = np.linalg.norm(meas.z[mc] - st.x[tc, 0:2], axis=1) / e_exp[pos]
        else:
            nu = meas.z[mc] - x_ref
            S = meas.R[mc] + P_ref
            d2 = np.einsum("mi,mij,mj->m", nu, inv2(S), nu)
            # NEES / dof averages 1 for a calibrated reporter and rises as the variance ratio;
            # the distance form (sqrt, Rayleigh-normalised) averages 1 and rises as its sqrt
            sds = d2 / 2.0 if self.sds == "nees" else np.sqrt(d2) / RAYLEIGH_MEAN
        self.last_sds = sds
        self.last_sds_reporter = rc
        # --- missed detections of confirmed existing tracks with >= 3 reporters ----------
        scored = (meas.present & ~st.excluded)[:, None]
        fu = self.fusion
        strong = exists & fu.confirmed & (n_rep >= self.min_reporters)
        miss = scored & st.see & ~st.yes & strong[None, :]
        miss_p, _ = np.nonzero(miss)
        who = np.concatenate([rc, miss_p, meas.reporter[ghost_rep]])
        val = np.concatenate([sds, np.full(miss_p.size + ghost_rep.size, self.rho)])
        frames = self.buffer.push(who, val)
        del tc
        return curated, exists, ghost, frames
