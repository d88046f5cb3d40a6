"""TruPercept trust (Hurl et al., IV 2020), the DAC paper's baseline (docs/trust.md).

No authentication, no consensus, no existence vote: it trusts the wire and scores detections by
what the other participants that detected the object report. Scores are higher = better.

``rule="reimplementation"`` (default) is the CONClave authors' re-implementation, read from
their public code (eandert/One_Tenth_Scale_Autonomous_Vehicle), with its missed-frame bug fixed:

- *match*: a detection matches an object when it falls in the same global-fusion track
  (``match="track"``; their IoU line is commented out). ``match="iou"`` adds the paper text's
  box IoU >= ``iou`` (0.5) with the track's box.
- *rating*: the per-detection trust of reporter i on track t is
  ``sum_j vis_j conf_j / sum_j vis_j`` over the **other reporters** j of t whose visible fraction
  of t is at least ``min_visibility`` (participants that did not detect t add nothing); no frame
  when no other reporter rates it. CAV poses are neither scored nor rating anyone (no owner term).
- *missed objects*: a 0 frame for each confirmed track with at least ``min_reporters`` (3)
  reporters that i should see and did not report (``missed="fixed"``); ``missed="authors"`` keeps
  their code's bug, a 0 frame for every such visible track, reported or not.
- no frames before the ``warmup_s`` (25 s) warm-up; revolving buffer of 200, score = mean once
  more than 100 frames are in;
- fusion weight: the covariance times ``1 / (score / reference)``, the reference being the
  participant's own first score after the warm-up (their runner normalises by the score at
  injection, which an online defense does not know; the first score is the clean one).

``rule="original"`` is TruPercept's own vehicle trust: a match is a box IoU >= ``iou`` (0.1, the
original code's 3-D threshold), message trust ``m = clip(sum c e / sum c, -1, 1)`` over
evaluators j != i with certainty ``c`` linear in the visible fraction (0 outside FOV and range; 1
for the evaluator's own vehicle) and ``e`` = its confidence if it detected the object, -1 if not
(1 for its own vehicle); ``m = 0`` when nobody can rate the detection; the vehicle trust is
``max(0, sum s m / sum s)`` over all its detections ever (s = the detection's confidence), 0.5
before any. TruPercept re-weights each detection's confidence by its reporter's trust; over
covariance fusion that is the covariance times ``1 / trust``.

Camera confidence: TruPercept reads the detector confidence the reports carry
(``TrackSet.confidence``); the environment's sensing model sets it from the distance to the
target (docs/trust.md).
"""

from __future__ import annotations

import numpy as np

from conclave_env.defense.fusion import FusionParams
from conclave_env.defense.online_flag import OnlineFlag
from conclave_env.defense.trust_base import FusionTrustStage, RoundState, ScoreBuffer
from conclave_env.report import SensingReport

RULES = ("reimplementation", "original")
MATCHES = ("track", "iou")
MISSED = ("fixed", "authors")


def aligned_iou(c1, s1, h1, c2, s2) -> np.ndarray:
    """IoU of boxes 2 (centre c2, size s2) with boxes 1 (c1, s1, heading h1), both taken in
    box 1's frame (box 2's heading difference is ignored: an approximation of 3-D IoU)."""
    d = c2 - c1
    cos, sin = np.cos(h1), np.sin(h1)
    dx, dy = np.abs(cos * d[:, 0] + sin * d[:, 1]), np.abs(-sin * d[:, 0] + cos * d[:, 1])
    ox = np.clip((s1[:, 0] + s2[:, 0]) / 2 - dx, 0.0, np.minimum(s1[:, 0], s2[:, 0]))
    oy = np.clip((s1[:, 1] + s2[:, 1]) / 2 - dy, 0.0, np.minimum(s1[:, 1], s2[:, 1]))
    inter = ox * oy
    return inter / (s1[:, 0] * s1[:, 1] + s2[:, 0] * s2[:, 1] - inter)


class TruPerceptTrust(FusionTrustStage):
    """TruPercept's trust stage over the same global fusion (score higher = better).

    Args:
        rule: "reimplementation" (the DAC paper's baseline) or "original" (Hurl et al.).
        match: reimplementation only: "track" (same global-fusion track, the authors' code) or
            "iou" (also box IoU >= ``iou``, the DAC paper's text).
        missed: reimplementation only: "fixed" (a 0 frame for a strong track not reported) or
            "authors" (their code's bug: for every strong visible track, reported or not).
        buffer, min_frames: revolving buffer of the re-implementation (200, score once > 100).
        iou: box IoU threshold; default 0.5 for ``match="iou"``, 0.1 for the original rule.
        min_reporters: a missed-object frame needs a confirmed track with this many reporters.
        flag_ratio: flagged when the score falls to this x its own score 60 rounds ago (0.8).
    """

    name = "trupercept"
    higher_is_worse = False

    def __init__(
        self,
        rule: str = "reimplementation",
        match: str = "track",
        missed: str = "fixed",
        buffer: int = 200,
        min_frames: int = 100,
        iou: float | None = None,
        min_reporters: int = 3,
        flag_ratio: float = 0.8,
        fusion: FusionParams | None = None,
        min_visibility: float = 0.5,
        n_rays: int = 8,
        warmup_s: float = 25.0,
    ) -> None:
        for field, value, allowed in (
            ("rule", rule, RULES),
            ("match", match, MATCHES),
            ("missed", missed, MISSED),
        ):
            if value not in allowed:
                raise ValueError(f"{field}: must be one of {allowed}, got {value!r}")
        super().__init__(fusion, min_visibility, n_rays, warmup_s)
        self.rule, self.match, self.missed = rule, match, missed
        self.buffer_size, self.min_frames = buffer, min_frames
        if iou is None:
            iou = 0.1 if rule == "original" else 0.5
        self.iou, self.min_reporters, self.flag_ratio = iou, min_reporters, flag_ratio
        self._now = 0.0

    def _reset_scores(self) -> None:
        n = len(self.participants)
        self.buffer = ScoreBuffer(n, self.buffer_size)
        self._online = OnlineFlag(n, False, ratio=1.0 / self.flag_ratio)
        self.num = np.zeros(n)  # original rule: sum s m
        self.den = np.zeros(n)  # sum s
        self.reference = np.full(n, np.nan)  # own first score: the fusion weight's reference

    def score(self, round: int, time: float, reports: dict[str, SensingReport]):
        self._now = time
        return super().score(round, time, reports)

    def _scores(self) -> np.ndarray:
        if self.rule == "original":
            with np.errstate(invalid="ignore", divide="ignore"):
                return np.where(self.den > 0, np.maximum(0.0, self.num / self.den), 0.5)
        return self.buffer.mean(self.min_frames)

    def _weights(self) -> tuple[np.ndarray, np.ndarray]:
        if self.rule == "original":
            s = self._scores()
            ok = np.isfinite(s)
            return np.where(ok, 1.0 / np.maximum(s, 1e-3), 1.0), ok & (s <= 0.0)
        # the same buffer version gives the same scores, and against the references the
        # last call left (it set those of the scores it saw first) the same weights
        b = self.buffer
        cache = getattr(self, "_weight_cache", None)
        if (
            cache is None
            or cache[0] is not b
            or cache[1] != b.version
            or cache[2] != self.reference.tobytes()
        ):
            w, drop = self._buffer_weights()
            cache = self._weight_cache = (b, b.version, self.reference.tobytes(), w, drop)
        return cache[3].copy(), cache[4].copy()

    def _buffer_weights(self) -> tuple[np.ndarray, np.ndarray]:
        s = self._scores()
        ok = np.isfinite(s)
        first = ok & np.isnan(self.reference)
        self.reference[first] = s[first]
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(ok, self.reference / np.maximum(s, 1e-3), 1.0)
        return np.where(np.isfinite(w), w, 1.0), ok & (s <= 0.0)

    def _flags(self, scores: np.ndarray) -> np.ndarray:
        return self._online.update(scores)

    def _matches(self, st: RoundState, iou: float | None) -> tuple[np.ndarray, np.ndarray]:
        """(measurement rows, their tracks) that match, with an optional box-IoU test."""
        meas, assoc, fu = st.meas, st.assoc, self.fusion
        m = ((assoc.match >= 0) & st.active).nonzero()[0]
        t = assoc.match[m]
        if iou is not None:
            ok = aligned_iou(st.x[t, 0:2], fu.size[t], fu.heading[t], meas.z[m], meas.size[m])
            m, t = m[ok >= iou], t[ok >= iou]
        return m, t

    def _score_round(self, st: RoundState):
        n_p, n_t = st.yes.shape
        exists = st.yes.any(0)
        none = np.zeros(n_p, dtype=np.int64)
        if self.rule == "original":
            return st.active, exists, np.zeros(n_t, dtype=bool), self._original(st)
        if self._now - self.start_time < self.warmup_s:
            return st.active, exists, np.zeros(n_t, dtype=bool), none
        meas = st.meas
        m, t = self._matches(st, self.iou if self.match == "iou" else None)
        keep = ~meas.is_pose[m]  # CAV poses: not scored, not rating
        m, t = m[keep], t[keep]
        r = meas.reporter[m]
        det = np.zeros((n_p, n_t), dtype=bool)
        det[r, t] = True
        conf = np.zeros((n_p, n_t))
        conf[r, t] = meas.confidence[m]
        v = np.where(det & st.see, st.vis, 0.0)  # the reporters that can rate
        num = (v * conf).sum(0)[t] - v[r, t] * conf[r, t]
        den = v.sum(0)[t] - v[r, t]
        rated = den > 1e-12
        val = num[rated] / den[rated]
        scoring = (meas.present & ~st.excluded)[:, None]
        strong = self.fusion.confirmed & (det.sum(0) >= self.min_reporters)
        miss = scoring & st.see & strong[None, :]
        if self.missed == "fixed":
            miss &= ~det
        miss_p, _ = np.nonzero(miss)
        who = np.concatenate([r[rated], miss_p])
        frames = self.buffer.push(who, np.concatenate([val, np.zeros(miss_p.size)]))
        return st.active, exists, np.zeros(n_t, dtype=bool), frames

    def _original(self, st: RoundState) -> np.ndarray:
        """Hurl et al.'s message and vehicle trust; returns the frames per participant."""
        meas, (n_p, n_t) = st.meas, st.yes.shape
        m, t = self._matches(st, self.iou)
        r = meas.reporter[m]
        det = np.zeros((n_p, n_t), dtype=bool)
        det[r, t] = True
        conf = np.zeros((n_p, n_t))
        conf[r, t] = meas.confidence[m]
        present = meas.present & ~st.excluded
        pose = np.where(present[:, None], meas.pose, 0.0)
        covers, _, _ = self.layout.coverage(pose, st.x[:, 0:2])
        c = np.where(self.layout.per_participant(covers) & present[:, None], st.vis, 0.0)
        own_p = (st.own >= 0).nonzero()[0]
        c[own_p, st.own[own_p]] = 1.0
        e = np.where(det, conf, -1.0)
        e[own_p, st.own[own_p]] = 1.0
        num = (c * e).sum(0)[t] - c[r, t] * e[r, t]
        den = c.sum(0)[t] - c[r, t]
        with np.errstate(invalid="ignore", divide="ignore"):
            msg = np.where(den > 1e-12, np.clip(num / den, -1.0, 1.0), 0.0)
        s = meas.confidence[m]
        np.add.at(self.num, r, s * msg)
        np.add.at(self.den, r, s)
        return np.bincount(r, minlength=n_p)
