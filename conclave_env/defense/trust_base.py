"""The trust stage: agreed reports in, trust scores, online flags and fused tracks out.

``TrustStage`` is the interface; ``FusionTrustStage`` runs the shared round (global fusion of
Algorithm 2 with a hook for the scoring in between the preliminary and the final update);
``NoTrust`` is the paper's "without trust scoring" baseline: the same fusion of every report.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from conclave_env.defense.base import FusedTracks, ParticipantInfo
from conclave_env.defense.fusion import Association, FusionParams, GlobalFusion
from conclave_env.defense.measurements import Measurements, build_measurements
from conclave_env.defense.observability import SensorLayout, should_see
from conclave_env.report import SensingReport

#: granularity of the trust weights on the reported covariances
WEIGHT_STEP = 0.05


@dataclass
class TrustOutcome:
    """The trust stage's result for one round."""

    trust: dict[str, float]  # score per participant, NaN before a score exists
    flagged: dict[str, bool]  # the online decision (no ground truth, no fault start)
    #: None, "trust", or why the minimums excluded it: "above-registered-error" (the paper's
    #: enforceMinimums), "below-minimum-accuracy" (the floor), "minimum-range-fov" (registry)
    reasons: dict[str, str | None]
    fused: FusedTracks
    track_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    #: (m, P) whether participant p's curated report contributed to fused track i
    contributors: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    participants: tuple[str, ...] = ()
    weights: dict[str, float] = field(default_factory=dict)  # covariance factor in fusion
    excluded: dict[str, bool] = field(default_factory=dict)  # left out of the final fusion
    frames: dict[str, int] = field(default_factory=dict)  # score frames added this round


class TrustStage(ABC):
    """Scores the agreed reports of each round and fuses them."""

    name: str = "trust"
    #: whether a rising score means less trust (CONClave's SDS) or a falling one (TruPercept)
    higher_is_worse: bool = True

    @abstractmethod
    def reset(self, participants: tuple[ParticipantInfo, ...], rng: np.random.Generator) -> None:
        """Start an episode with the public registry ``participants``; randomness from ``rng``."""

    @abstractmethod
    def score(self, round: int, time: float, reports: dict[str, SensingReport]) -> TrustOutcome:
        """Score and fuse one round's agreed reports (senders may be missing)."""

    def fork_shared(self) -> tuple:
        """Parts no ``score`` call mutates, which ``Defense.fork`` may share (none by default)."""
        return ()


class ScoreBuffer:
    """Revolving buffers of score frames, one per participant, pushed in vectorized batches."""

    def __init__(self, n: int, capacity: int = 200) -> None:
        self.capacity = capacity
        self.data = np.zeros((n, capacity))
        self.head = np.zeros(n, dtype=np.int64)
        self.count = np.zeros(n, dtype=np.int64)
        self.version = 0  # bumped by every push that adds frames

    def push(self, who: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Append ``values`` to the buffers of ``who`` in order; returns frames per participant."""
        n = self.data.shape[0]
        added = np.bincount(who, minlength=n)
        if who.size == 0:
            return added
        order = who.argsort(kind="stable")
        w = who[order]
        start = np.concatenate([[0], added.cumsum()[:-1]])
        rank = np.arange(w.size) - start[w]
        self.data[w, (self.head[w] + rank) % self.capacity] = values[order]
        self.version += 1
        self.head = (self.head + added) % self.capacity
        self.count = np.minimum(self.count + added, self.capacity)
        return added

    def mean(self, min_frames: int) -> np.ndarray:
        """Buffer means, NaN until a buffer holds more than ``min_frames`` frames."""
        cache = getattr(self, "_mean_cache", None)
        if cache is None or cache[0] != (self.version, min_frames):
            cache = self._mean_cache = ((self.version, min_frames), self._mean(min_frames))
        return cache[1].copy()

    def _mean(self, min_frames: int) -> np.ndarray:
        # a full buffer (count == capacity) has every slot valid
        valid = np.arange(self.capacity)[None, :] < self.count[:, None]
        s = np.where(valid, self.data, 0.0).sum(1)
        with np.errstate(invalid="ignore", divide="ignore"):
            m = s / self.count
        return np.where(self.count > min_frames, m, np.nan)


@dataclass
class RoundState:
    """What the scoring hook sees of a round."""

    meas: Measurements
    assoc: Association
    active: np.ndarray  # (M,) measurement takes part (its reporter is not left out)
    excluded: np.ndarray  # (P,) participant left out of scoring and fusion this round
    x: np.ndarray  # (T, 4) preliminary posterior
    P: np.ndarray  # (T, 4, 4)
    yes: np.ndarray  # (P, T) participant reported the track (a matched measurement)
    own: np.ndarray  # (P,) the participant's own vehicle track, -1 if none
    see: np.ndarray | None = None  # (P, T) should have seen it (observability stages only)
    vis: np.ndarray | None = None  # (P, T) visible fraction


class FusionTrustStage(TrustStage):
    """Shared round: predict, associate, preliminary update, score (hook), final update."""

    uses_observability = True
    #: numeric kernels of the fusion and the observability model (conclave_env/kernels)
    kernels = "auto"

    def __init__(
        self,
        fusion: FusionParams | None = None,
        min_visibility: float = 0.5,
        n_rays: int = 8,
        warmup_s: float = 25.0,
    ) -> None:
        self.fusion_params = fusion or FusionParams()
        self.warmup_s = warmup_s
        self.min_visibility = min_visibility
        self.n_rays = n_rays
        self.participants: tuple[ParticipantInfo, ...] = ()

    def reset(self, participants: tuple[ParticipantInfo, ...], rng: np.random.Generator) -> None:
        self.participants = tuple(participants)
        self.names = tuple(p.name for p in participants)
        self.rng = rng
        self.layout = SensorLayout.of(self.participants)
        self.fusion = GlobalFusion(self.fusion_params, len(participants), self.kernels)
        self.start_time: float | None = None
        self._reset_scores()

    def fork_shared(self) -> tuple:
        """The registry and what is derived from it at reset (never mutated by ``score``)."""
        if not hasattr(self, "layout"):  # not reset yet
            return ()
        return (self.participants, self.names, self.layout, self.fusion_params)

    # --- hooks ---------------------------------------------------------------------------
    def _reset_scores(self) -> None:
        """Per-episode scoring state."""

    def _excluded(self, meas: Measurements) -> np.ndarray:
        """Participants left out of scoring and fusion this round."""
        return np.zeros(len(self.participants), dtype=bool)

    def _exclusion_reason(self, p: int) -> str:
        """Why participant ``p`` was left out this round (``_excluded``)."""
        return "below-minimum-accuracy"

    def _weights(self) -> tuple[np.ndarray, np.ndarray]:
        """(covariance factor (P,), dropped from fusion (P,)) from the current scores."""
        n = len(self.participants)
        return np.ones(n), np.zeros(n, dtype=bool)

    def _fusion_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """``_weights`` with the factor rounded to ``WEIGHT_STEP`` (a score moving by less
        leaves the fusion as it was, so the final update can reuse the preliminary one)."""
        w, drop = self._weights()
        return np.maximum(np.rint(w / WEIGHT_STEP) * WEIGHT_STEP, WEIGHT_STEP), drop  # = np.round

    def _score_round(self, st: RoundState) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Score the round; returns (curated (M,), exists (T,), ghost (T,), frames (P,))."""
        n_t = st.x.shape[0]
        exists = st.yes[~st.excluded].any(0) if n_t else np.zeros(0, dtype=bool)
        return st.active, exists, np.zeros(n_t, dtype=bool), np.zeros(len(self.names), int)

    def _scores(self) -> np.ndarray:
        return np.full(len(self.participants), np.nan)

    def _flags(self, scores: np.ndarray) -> np.ndarray:
        return np.zeros(scores.shape, dtype=bool)

    # --- the round -----------------------------------------------------------------------
    def score(self, round: int, time: float, reports: dict[str, SensingReport]) -> TrustOutcome:
        fu = self.fusion
        if self.start_time is None:
            self.start_time = time
        meas = build_measurements(reports, self.participants)
        fu.predict(time)
        excluded = self._excluded(meas)
        active = ~excluded[meas.reporter]
        w0, drop0 = self._fusion_weights()
        assoc = fu.associate(meas, w0, active)
        assoc = fu.birth(meas, assoc, active)
        x1, P1 = fu.update(meas, assoc, w0, active & ~drop0[meas.reporter])
        n_p, n_t = len(self.participants), len(fu)
        yes = np.zeros((n_p, n_t), dtype=bool)
        mm = ((assoc.match >= 0) & active).nonzero()[0]
        yes[meas.reporter[mm], assoc.match[mm]] = True
        own = np.full(n_p, -1)
        pm = mm[meas.is_pose[mm]]
        own[meas.reporter[pm]] = assoc.match[pm]
        st = RoundState(meas, assoc, active, excluded, x1, P1, yes, own)
        if self.uses_observability:
            st.see, st.vis = should_see(
                self.layout,
                meas.pose,
                meas.present & ~excluded,
                x1[:, 0:2],
                fu.size,
                fu.heading,
                own,
                self.min_visibility,
                self.n_rays,
                fu.kernels,
            )
        curated, exists, ghost, frames = self._score_round(st)
        w1, drop1 = self._fusion_weights()
        include = curated & ~drop1[meas.reporter]
        x2, P2 = fu.update(meas, assoc, w1, include)
        output = fu.commit(x2, P2, meas, assoc, include, exists, ghost)
        scores = self._scores()
        flags = self._flags(scores) & meas.present & (time - self.start_time >= self.warmup_s)
        reasons = self._reasons(flags, excluded)
        contrib = np.zeros((n_t, n_p), dtype=bool)
        mi = ((assoc.match >= 0) & include).nonzero()[0]
        contrib[assoc.match[mi], meas.reporter[mi]] = True
        outcome = TrustOutcome(
            trust=dict(zip(self.names, scores.tolist(), strict=True)),
            flagged={
                n: f or e
                for n, f, e in zip(self.names, flags.tolist(), excluded.tolist(), strict=True)
            },
            reasons=reasons,
            fused=fu.fused(output),
            track_ids=fu.ids[output].copy(),
            contributors=contrib[output],
            participants=self.names,
            weights=dict(zip(self.names, w1.tolist(), strict=True)),
            excluded={
                n: d or e
                for n, d, e in zip(self.names, drop1.tolist(), excluded.tolist(), strict=True)
            },
            frames=dict(zip(self.names, np.asarray(frames).tolist(), strict=True)),
        )
        fu.prune()
        return outcome

    def _reasons(self, flags: np.ndarray, excluded: np.ndarray) -> dict[str, str | None]:
        out: dict[str, str | None] = {}
        for p, (n, f, e) in enumerate(
            zip(self.names, flags.tolist(), excluded.tolist(), strict=True)
        ):
            out[n] = self._exclusion_reason(p) if e else ("trust" if f else None)
        return out


class NoTrust(FusionTrustStage):
    """The paper's "without trust scoring": the same global fusion of every report, unweighted."""

    name = "none"
    uses_observability = False
