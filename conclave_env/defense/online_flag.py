"""The online flag: the defense's own decision each round, from its scores alone.

No ground truth and no knowledge of when a fault starts. Two tests, either flags:

- a change detector, the paper's rule run online: the participant's score relative to the fleet
  median has moved by ``ratio`` against its own relative score ``lookback`` rounds earlier
  (CONClave: risen to 1.2x; TruPercept: fallen to 0.8x). Relative to the fleet, as the paper's
  authors normalise by the fleet mean: a disturbance that raises every honest score (a spoofer
  pulling the fused picture) moves the median too, and does not flag the honest. The flag then
  latches, against that earlier reference, until the relative score comes back within
  ``release`` of it, so a persistent fault stays flagged after its first minute. The relative
  score must also stand ``level`` beyond the fleet median (1.25x, or 1/1.25 for falling scores):
  honest relative scores wander within about 0.88-1.18 over ten minutes, so a rise from 0.9 to
  1.09 is drift, not a fault.
- a fleet check, for a participant faulty from the start (it has no clean history): the score
  is beyond ``fleet_ratio`` of the fleet median (1.5x for rising scores, 1/1.5 for falling).
  Honest participants with different sensors differ in score; the fleet margin is wide enough
  for that, while the change detector compares each participant only with itself.
"""

from __future__ import annotations

import numpy as np


def median(v: np.ndarray) -> float:
    """``np.median`` of a 1-D array without NaN, bitwise (the middle of the sorted values, or
    the mean of the two middle ones, summed then halved as ``np.mean`` does), without its
    overhead on the handful of values a fleet has."""
    s = np.sort(v)
    n = s.size
    if n % 2:
        return s[n // 2]
    return (s[n // 2 - 1] + s[n // 2]) / 2.0


class OnlineFlag:
    """Per-participant change detection with latching, plus a Byzantine-tolerant fleet check."""

    def __init__(
        self,
        n: int,
        higher_is_worse: bool,
        ratio: float = 1.2,
        lookback: int = 60,
        release: float = 1.1,
        level: float = 1.25,
        fleet_ratio: float = 1.5,
        min_scored: int = 3,
    ) -> None:
        self.n, self.higher_is_worse = n, higher_is_worse
        self.ratio, self.lookback, self.release = ratio, lookback, release
        self.fleet_ratio, self.min_scored, self.level = fleet_ratio, min_scored, level
        self.history = np.full((lookback, n), np.nan)
        self.count = 0
        self.latched = np.zeros(n, dtype=bool)
        self.reference = np.full(n, np.nan)

    def _deviation(self, scores: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Relative move of ``scores`` against ``reference`` (0 where undefined); the caller
        holds ``np.errstate(divide="ignore", invalid="ignore")``."""
        d = scores / reference if self.higher_is_worse else reference / scores
        return np.where(np.isfinite(d), d, 0.0)

    def update(self, scores: np.ndarray) -> np.ndarray:
        """This round's flags from this round's scores (NaN: no score yet)."""
        scores = np.asarray(scores, float)
        ok = np.isfinite(scores)
        nan = np.full(self.n, np.nan)
        if np.count_nonzero(ok) >= self.min_scored:
            with np.errstate(divide="ignore", invalid="ignore"):  # a fleet median of 0: inf/NaN
                scores = scores / median(scores[ok])
        else:
            scores = nan  # too few scores for a fleet reference
        slot = self.count % self.lookback
        past = self.history[slot] if self.count >= self.lookback else nan
        with np.errstate(divide="ignore", invalid="ignore"):
            # beyond the fleet median by `level`: the deviation from 1
            high = self._deviation(scores, np.ones(self.n)) >= self.level
            new = ~self.latched & high & (self._deviation(scores, past) >= self.ratio)
            self.reference[new] = past[new]
            self.latched |= new
            back = self.latched & (self._deviation(scores, self.reference) < self.release)
            self.latched &= ~back
            self.history[slot] = scores
            self.count += 1
            if self.higher_is_worse:
                fleet = scores >= self.fleet_ratio
            else:
                fleet = scores <= 1.0 / self.fleet_ratio
        return self.latched | fleet
