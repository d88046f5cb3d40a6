"""The paper's detection rule on trust traces, and the threshold sweep beyond it.

Detected: within ``window_s`` after the fault starts, the target's score crosses ``ratio`` x its
own score at fault start (rises for CONClave, whose score grows with error; falls to ``fall``
= 0.8x for TruPercept, whose score shrinks), or the protocol rejects it. The baseline is the last
score the defense had at or before the fault start. A fault with start S acts on the round that
ends at S (the round covering (S - 1, S]); time to detection counts from the start of that
round to the end of the detecting round, so a first-round detection takes one round.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PAPER_RATIO = 1.2  # CONClave's score rises to 1.2x
PAPER_FALL = 0.8  # TruPercept's score falls to 0.8x
PAPER_WINDOW_S = 60.0


@dataclass(frozen=True)
class DetectionResult:
    detected: bool
    ttd_s: float | None
    by: str | None  # "protocol" | "minimums" | "trust" | None
    #: the largest deviation reached in the window, as a ratio >= 1 in the direction of
    #: distrust (score/baseline for rising scores, baseline/score for falling ones); NaN if
    #: there was no baseline. Rejection counts as infinity. Used for the threshold sweep.
    peak_ratio: float


def deviation(scores: np.ndarray, baseline: float, higher_is_worse: bool) -> np.ndarray:
    """Each score's ratio to the baseline in the direction of distrust (``baseline`` > 0).

    A falling score that reaches 0 is the largest distrust there is: its deviation is +inf
    (not NaN), so it crosses every threshold. Missing scores (NaN) stay NaN.
    """
    scores = np.asarray(scores, float)
    if higher_is_worse:
        return scores / baseline
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(scores <= 0, np.inf, baseline / scores)


def detect(
    times: np.ndarray,
    scores: np.ndarray,
    rejected: np.ndarray,
    start: float,
    higher_is_worse: bool,
    round_s: float = 1.0,
    ratio: float = PAPER_RATIO,
    window_s: float = PAPER_WINDOW_S,
    fall: float = PAPER_FALL,
    excluded: np.ndarray | None = None,
) -> DetectionResult:
    """Apply the paper's rule to one participant's trace (times are round end times).

    Deviations are ratios >= 1 in the direction of distrust, so a fall to ``fall`` x is a
    deviation of 1 / ``fall``. ``rejected`` marks the protocol's rejections, ``excluded`` the
    rounds the trust stage's minimums left the participant out: either detects, and ``by``
    names the mechanism of the first detecting round ("protocol", "minimums" or "trust").
    """
    threshold = ratio if higher_is_worse else 1.0 / fall
    times = np.asarray(times, float)
    scores = np.asarray(scores, float)
    rejected = np.asarray(rejected, bool)
    origin = start - round_s
    before = (times < start) & np.isfinite(scores)
    window = (times >= start) & (times <= origin + window_s)
    baseline = scores[before][-1] if before.any() else np.nan
    dev = np.full(times.shape, np.nan)
    if np.isfinite(baseline) and baseline > 0:
        dev = deviation(scores, baseline, higher_is_worse)
    crossed = window & (dev >= threshold)  # NaN (no score) never crosses
    rej = window & rejected
    exc = window & (np.zeros(times.shape, bool) if excluded is None else np.asarray(excluded, bool))
    hits = crossed | rej | exc
    in_window = dev[window]
    peak = float(np.nanmax(in_window)) if (~np.isnan(in_window)).any() else float("nan")
    if rej.any() or exc.any():
        peak = float("inf")
    if not hits.any():
        return DetectionResult(False, None, None, peak)
    first = int(np.flatnonzero(hits)[0])
    by = "protocol" if rej[first] else ("minimums" if exc[first] else "trust")
    return DetectionResult(True, float(times[first] - origin), by, peak)


def rate_at(peaks: np.ndarray, threshold: float) -> float:
    """Share of traces whose peak deviation reaches ``threshold`` (NaN peaks never do)."""
    peaks = np.asarray(peaks, float)
    if peaks.size == 0:
        return float("nan")
    return float(np.mean(np.nan_to_num(peaks, nan=-np.inf) >= threshold))
