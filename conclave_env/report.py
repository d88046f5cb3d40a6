"""The sensing report: what one participant tells the others at the end of a round.

Everything is in the global frame (metres, m/s, radians, counter-clockwise from +x).
Arrays are float64; ``k`` is the number of local tracks in the report.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np


@dataclass(frozen=True)
class TrackSet:
    """Local tracks of one participant, as arrays over k tracks."""

    position: np.ndarray  # (k, 2) x, y
    covariance: np.ndarray  # (k, 2, 2) position covariance, localization included
    velocity: np.ndarray  # (k, 2) vx, vy
    size: np.ndarray  # (k, 2) length, width of the box
    heading: np.ndarray  # (k,) box heading
    confidence: np.ndarray  # (k,) detector confidence in [0, 1]

    @staticmethod
    def empty() -> TrackSet:
        """A track set with no tracks."""
        return TrackSet(
            np.zeros((0, 2)),
            np.zeros((0, 2, 2)),
            np.zeros((0, 2)),
            np.zeros((0, 2)),
            np.zeros(0),
            np.zeros(0),
        )

    def __len__(self) -> int:
        return int(self.position.shape[0])

    def select(self, index: np.ndarray) -> TrackSet:
        """The tracks at ``index`` (a boolean mask or integer indices)."""
        return TrackSet(
            self.position[index],
            self.covariance[index],
            self.velocity[index],
            self.size[index],
            self.heading[index],
            self.confidence[index],
        )

    @staticmethod
    def concat(parts: list[TrackSet]) -> TrackSet:
        """All tracks of ``parts``, in order."""
        if not parts:
            return TrackSet.empty()
        return TrackSet(
            *(
                np.concatenate([getattr(p, name) for p in parts])
                for name in ("position", "covariance", "velocity", "size", "heading", "confidence")
            )
        )

    def equals(self, other: TrackSet) -> bool:
        """Exact equality of every array."""
        return all(
            np.array_equal(getattr(self, n), getattr(other, n))
            for n in ("position", "covariance", "velocity", "size", "heading", "confidence")
        )


@dataclass(frozen=True)
class SensingReport:
    """One participant's report for one round: its tracks and its own believed pose."""

    sender: str
    round: int
    time: float
    pose: np.ndarray  # (3,) believed x, y, heading
    pose_cov: np.ndarray  # (2, 2) covariance of the believed position
    speed: float  # believed own speed, m/s
    tracks: TrackSet = field(default_factory=TrackSet.empty)

    def with_tracks(self, tracks: TrackSet) -> SensingReport:
        """A copy with other tracks."""
        return replace(self, tracks=tracks)

    def equals(self, other: SensingReport) -> bool:
        """Exact equality of every field."""
        return (
            self.sender == other.sender
            and self.round == other.round
            and self.time == other.time
            and np.array_equal(self.pose, other.pose)
            and np.array_equal(self.pose_cov, other.pose_cov)
            and self.speed == other.speed
            and self.tracks.equals(other.tracks)
        )


def _read_only(report: SensingReport) -> bool:
    t = report.tracks
    return not (
        report.pose.flags.writeable
        or report.pose_cov.flags.writeable
        or t.position.flags.writeable
        or t.covariance.flags.writeable
        or t.velocity.flags.writeable
        or t.size.flags.writeable
        or t.heading.flags.writeable
        or t.confidence.flags.writeable
    )


class SharedRounds:
    """Results computed from a round's reports, kept by the reports' identity, for reports
    nobody may write: every array read-only, as a ``SensingMemo`` shares them between the
    copies of an episode (a campaign's tests under each defense sense a round once).

    A pure function of the reports (validation, their flattening for fusion) is then computed
    once for every copy that agrees on the very same report objects. The objects are held
    with the result, so their identities stay theirs; reports with a writable array (every
    report outside a shared memo, and every one an action or a fault changed) are never kept.
    Bounded: the oldest entries go first.
    """

    def __init__(self, size: int = 256) -> None:
        self.size = int(size)
        self._entries: dict[tuple, tuple] = {}

    @staticmethod
    def key(items: tuple, context: Any = None) -> tuple | None:
        """The key of ``items`` (a reports dict's ``(name, report)`` items) under ``context``
        (what else the result depends on, hashable), or None if a report may be written."""
        try:
            if not all(_read_only(r) for _, r in items):
                return None
        except AttributeError:  # not a SensingReport of arrays: computed, never kept
            return None
        return (context, tuple((n, id(r)) for n, r in items))

    def get(self, key: tuple | None, items: tuple) -> Any:
        """The result kept for ``key`` (the same objects), else None."""
        if key is None:
            return None
        hit = self._entries.get(key)
        if hit is None or len(hit[0]) != len(items):
            return None
        if not all(a is b for (_, a), (_, b) in zip(hit[0], items, strict=True)):
            return None
        return hit[1]

    def put(self, key: tuple | None, items: tuple, result: Any) -> None:
        if key is None:
            return
        entries = self._entries
        while len(entries) >= self.size:
            del entries[next(iter(entries))]
        entries[key] = (items, result)
