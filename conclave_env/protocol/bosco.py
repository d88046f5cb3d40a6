"""Bosco one-step Byzantine consensus (Song & van Renesse, 2008), with integer thresholds.

Values are small non-negative integers (ids of report digests; 0 = "nothing received").
Vectorized over the senders being agreed on: one call handles every sender of a round.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from conclave_env.errors import ConfigError

#: how the fault bound t follows from the roster's n when none is given explicitly
T_POLICIES = ("one-step", "max")


def max_t(n: int) -> int:
    """Largest t with n > 3t, the bound agreement (phase king) is safe for: floor((n - 1) / 3)."""
    return max(0, (n - 1) // 3)


def one_step_t(n: int) -> int:
    """Largest t with n > 5t, the bound Bosco decides in one step for (weakly one-step), so an
    honest round is single-shot; at least 1 wherever n > 3t allows it (n = 4, 5: t = 1 without
    the one-step path, since with t = 0 one Byzantine non-king could take every honest slot)."""
    return max(min(1, max_t(n)), (n - 1) // 5)


def default_t(n: int, policy: str | None = "one-step") -> int:
    """The fault bound of a roster of ``n`` under ``policy``: "one-step" (the default: the
    paper's single-shot consensus, ``one_step_t``) or "max" (the most insiders agreement
    survives, ``max_t``, at the price of t + 1 phase-king phases in every round for n > 6)."""
    if policy is None or policy == "one-step":
        return one_step_t(n)
    if policy == "max":
        return max_t(n)
    raise ConfigError("t", f"must be an integer or one of {T_POLICIES}, got {policy!r}")


MIN_ROSTER = 4  # the smallest roster that tolerates one Byzantine participant (n > 3t, t = 1)


@dataclass(frozen=True)
class BoscoConfig:
    """n processes, at most t Byzantine; n > 3t is required for safety."""

    n: int
    t: int

    @staticmethod
    def make(n: int, t: int | str | None = None) -> BoscoConfig:
        """The configuration of ``n`` processes with fault bound ``t``: an integer, or a policy
        of ``T_POLICIES`` (None: "one-step"); ConfigError naming ``t`` unless n > 3t."""
        if not isinstance(n, int) or n < 1:
            raise ConfigError("n", f"need at least one participant, got {n!r}")
        if t is None or isinstance(t, str):
            t = default_t(n, t)
        if not isinstance(t, int) or isinstance(t, bool) or t < 0:
            raise ConfigError(
                "t", f"must be a non-negative integer, {' or '.join(T_POLICIES)}, got {t!r}"
            )
        if n <= 3 * t:
            raise ConfigError("t", f"Bosco needs n > 3t; n={n}, t={t}")
        return BoscoConfig(n, t)

    @property
    def quorum(self) -> int:
        """Votes to wait for: n - t."""
        return self.n - self.t

    @property
    def decide_threshold(self) -> int:
        return (self.n + 3 * self.t) // 2 + 1

    @property
    def adopt_threshold(self) -> int:
        return (self.n - self.t) // 2 + 1

    @property
    def weakly_one_step(self) -> bool:
        return self.n > 5 * self.t

    @property
    def strongly_one_step(self) -> bool:
        return self.n > 7 * self.t


def column_counts(votes: np.ndarray, k: int) -> np.ndarray:
    """counts[s, v] = number of rows of ``votes`` (m, S) with value v in column s (v >= 0)."""
    m, s = votes.shape
    cols = np.broadcast_to(np.arange(s), (m, s))
    ok = votes >= 0
    keys = cols[ok] * k + votes[ok]
    return np.bincount(keys, minlength=s * k).reshape(s, k)


def bosco_step(
    first_votes: np.ndarray, own: np.ndarray, cfg: BoscoConfig
) -> tuple[np.ndarray, np.ndarray]:
    """One Bosco step for one process.

    ``first_votes`` (m, S): the first votes received (own included), in arrival order; only
    the first n - t count. Returns (new value per sender, decided per sender). With fewer than
    n - t votes (timeout) the process keeps its own value and decides nothing.
    """
    own = np.asarray(own, dtype=np.int64)
    s = own.shape[0]
    if first_votes.shape[0] < cfg.quorum or s == 0:
        return own.copy(), np.zeros(s, bool)
    votes = np.asarray(first_votes[: cfg.quorum], dtype=np.int64)
    k = int(max(votes.max(initial=0), own.max(initial=0))) + 1
    counts = column_counts(votes, k)
    best = counts.argmax(axis=1)
    top = counts[np.arange(s), best]
    decided = top >= cfg.decide_threshold
    # adopt: more than (n - t)/2 votes for v and no other value that popular (unique with n-t)
    second = np.sort(counts, axis=1)[:, -2] if k > 1 else np.zeros(s, np.int64)
    adopt = (top >= cfg.adopt_threshold) & (second < cfg.adopt_threshold)
    value = np.where(adopt | decided, best, own)
    return value, decided


def bosco_steps(
    first_votes: np.ndarray, own: np.ndarray, cfg: BoscoConfig
) -> tuple[np.ndarray, np.ndarray]:
    """``bosco_step`` for Q processes at once, each with a full quorum of votes.

    ``first_votes`` (Q, n - t, S): each process's first n - t votes (non-negative ids, own
    included); ``own`` (Q, S). Row q of the result equals ``bosco_step(first_votes[q], own[q],
    cfg)``: a shared value range only adds zero counts, which never win and never rank second
    above a real count.
    """
    votes = np.asarray(first_votes, dtype=np.int64)
    own = np.asarray(own, dtype=np.int64)
    q, m, s = votes.shape
    if q == 0 or s == 0:
        return own.copy(), np.zeros(own.shape, bool)
    if m != cfg.quorum or (votes < 0).any():
        raise ValueError("bosco_steps needs exactly n - t non-negative votes per process")
    k = int(max(votes.max(initial=0), own.max(initial=0))) + 1
    cell = (np.arange(q)[:, None, None] * s + np.arange(s)[None, None, :]) * k
    counts = np.bincount((cell + votes).reshape(-1), minlength=q * s * k).reshape(q, s, k)
    best = counts.argmax(axis=2)
    if k > 1:
        ranked = np.sort(counts, axis=2)
        top, second = ranked[..., -1], ranked[..., -2]
    else:
        top, second = counts[..., 0], np.zeros((q, s), np.int64)
    decided = top >= cfg.decide_threshold
    adopt = (top >= cfg.adopt_threshold) & (second < cfg.adopt_threshold)
    return np.where(adopt | decided, best, own), decided
