"""TruPercept trust (Hurl et al., IV 2020), the DAC paper's baseline (algorithms.md section 3).

No authentication, no consensus, no existence vote: it trusts the wire and scores detections by
what the other participants that should see the object report. Scores are higher = better.

``rule="reimplementation"`` (default) is the CONClave authors' re-implementation: a detection
matches an object when it falls in the same global-fusion track with box IoU >= ``iou`` (0.5);
the per-detection trust of reporter i on track t is ``sum_j vis_j conf_j / sum_j vis_j`` over the
other participants j that should see t (vis_j its visible fraction, conf_j its reported
confidence of t, 0 if it did not detect t; a participant whose own vehicle t is rates it 1 with
visibility 1); a 0 frame is added for each track i should see but did not detect (the
missed-frame bug of their code fixed). Frames go into a revolving buffer of 200; the score is
the mean once more than 100 frames are in.

``rule="original"`` is TruPercept's own vehicle trust: message trust
``m = clip(sum c e / sum c, -1, 1)`` over evaluators j != i with certainty ``c`` = visible
fraction (0 outside FOV/range; 1 for the evaluator's own vehicle) and ``e`` = its confidence if it
detected the object, -1 if not (1 for its own vehicle); the vehicle trust is
``max(0, sum s m / sum s)`` over all its detections ever (s = the detection's confidence),
0.5 before any.

Camera confidence: TruPercept reads the detector confidence the reports carry
(``TrackSet.confidence``); the environment's sensing model sets it from the distance to the
target (docs/trust.md). Fusion weight: the reporter's covariance is multiplied by 1 / score.
"""

from __future__ import annotations

import numpy as np

from conclave_env.defense.fusion import FusionParams
from conclave_env.defense.online_flag import OnlineFlag
from conclave_env.defense.trust_base import FusionTrustStage, RoundState, ScoreBuffer

RULES = ("reimplementation", "original")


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
        rule: "reimplementation" (the DAC paper's baseline) or "original".
        buffer, min_frames: revolving buffer of the re-implementation (200, score once > 100).
        iou: box IoU a detection needs with its track to count as a match.
        flag_ratio: flagged when the score falls to this x its own score 60 rounds ago (0.8).
    """

    name = "trupercept"
    higher_is_worse = False

    def __init__(
        self,
        rule: str = "reimplementation",
        buffer: int = 200,
        min_frames: int = 100,
        iou: float = 0.5,
        flag_ratio: float = 0.8,
        fusion: FusionParams | None = None,
        min_visibility: float = 0.5,
        n_rays: int = 8,
        warmup_s: float = 25.0,
    ) -> None:
        if rule not in RULES:
            raise ValueError(f"rule: must be one of {RULES}, got {rule!r}")
        super().__init__(fusion, min_visibility, n_rays, warmup_s)
        self.rule, self.buffer_size, self.min_frames = rule, buffer, min_frames
        self.iou, self.flag_ratio = iou, flag_ratio

    def _reset_scores(self) -> None:
        n = len(self.participants)
        self.buffer = ScoreBuffer(n, self.buffer_size)
        self._online = OnlineFlag(len(self.participants), False, ratio=1.0 / self.flag_ratio)
        self.num = np.zeros(n)  # original rule: sum s m
        self.den = np.zeros(n)  # sum s

    def _scores(self) -> np.ndarray:
        if self.rule == "original":
            with np.errstate(invalid="ignore", divide="ignore"):
                return np.where(self.den > 0, np.maximum(0.0, self.num / self.den), 0.5)
        return self.buffer.mean(self.min_frames)

    def _weights(self) -> tuple[np.ndarray, np.ndarray]:
        s = self._scores()
        ok = np.isfinite(s)
        w = np.where(ok, 1.0 / np.maximum(s, 1e-3), 1.0)
        return w, ok & (s <= 0.0)

    def _flags(self, scores: np.ndarray) -> np.ndarray:
        return self._online.update(scores)

    def _score_round(self, st: RoundState):
        meas, assoc, fu = st.meas, st.assoc, self.fusion
        n_p, n_t = st.yes.shape
        m = np.flatnonzero((assoc.match >= 0) & st.active)
        t = assoc.match[m]
        iou = aligned_iou(st.x[t, 0:2], fu.size[t], fu.heading[t], meas.z[m], meas.size[m])
        ok = iou >= self.iou
        m, t = m[ok], t[ok]
        r = meas.reporter[m]
        det = np.zeros((n_p, n_t), dtype=bool)
        det[r, t] = True
        conf = np.zeros((n_p, n_t))
        conf[r, t] = meas.confidence[m]
        vis = np.where(st.see, st.vis, 0.0)
        own_p = np.flatnonzero(st.own >= 0)
        vis[own_p, st.own[own_p]] = 1.0
        conf[own_p, st.own[own_p]] = 1.0
        if self.rule == "original":
            e = np.where(det, conf, -1.0)
            e[own_p, st.own[own_p]] = 1.0
            num_t, den_t = (vis * e).sum(0), vis.sum(0)
            num = num_t[t] - vis[r, t] * e[r, t]
            den = den_t[t] - vis[r, t]
            scored = den > 1e-12
            msg = np.clip(num[scored] / den[scored], -1.0, 1.0)
            s = meas.confidence[m][scored]
            np.add.at(self.num, r[scored], s * msg)
            np.add.at(self.den, r[scored], s)
            frames = np.bincount(r[scored], minlength=n_p)
        else:
            num_t, den_t = (vis * conf).sum(0), vis.sum(0)
            num = num_t[t] - vis[r, t] * conf[r, t]
            den = den_t[t] - vis[r, t]
            scored = den > 1e-12
            val = num[scored] / den[scored]
            scoring = (meas.present & ~st.excluded)[:, None]
            miss_p, _ = np.nonzero(scoring & st.see & ~det)
            who = np.concatenate([r[scored], miss_p])
            frames = self.buffer.push(who, np.concatenate([val, np.zeros(miss_p.size)]))
        exists = st.yes.any(0)
        return st.active, exists, np.zeros(n_t, dtype=bool), frames
