"""The sensing report: what one participant tells the others at the end of a round.

Everything is in the global frame (metres, m/s, radians, counter-clockwise from +x).
Arrays are float64; ``k`` is the number of local tracks in the report.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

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
