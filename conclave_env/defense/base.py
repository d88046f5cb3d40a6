"""The Defense interface: the consensus and trust stages of a round, behind one call."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from conclave_env.participants import ParticipantInfo, SensorSpec
from conclave_env.report import SensingReport

STATUSES = ("trusted", "distrusted", "rejected")
__all__ = [
    "STATUSES",
    "Defense",
    "FusedTracks",
    "ParticipantInfo",
    "ParticipantVerdict",
    "RoundInput",
    "SensorSpec",
    "Verdict",
]


@dataclass
class ParticipantVerdict:
    """The defense's word on one participant this round (no ground truth used)."""

    trust: float
    flagged: bool
    status: str = "trusted"
    reason: str | None = None


@dataclass
class FusedTracks:
    """The defense's fused picture of the scene."""

    position: np.ndarray  # (m, 2)
    covariance: np.ndarray  # (m, 2, 2)
    velocity: np.ndarray  # (m, 2)

    @staticmethod
    def empty() -> FusedTracks:
        return FusedTracks(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)))

    def __len__(self) -> int:
        return int(self.position.shape[0])


@dataclass
class RoundInput:
    """What the defense receives for one round."""

    round: int
    time: float
    reports: dict[str, SensingReport]  # the reports as each sender sent them
    faults: tuple = ()  # active faults of the transmit stage (they act inside the protocol)


@dataclass
class Verdict:
    """The outcome of one round's defense."""

    participants: dict[str, ParticipantVerdict]
    fused: FusedTracks
    transcript: list[tuple[int, str, str, bytes]] = field(default_factory=list)
    agreed: dict[str, SensingReport] = field(default_factory=dict)


class Defense(ABC):
    """Consensus + trust over the round's reports. Subclasses keep their own state per episode.

    ``Defense(auth=..., consensus=..., trust=...)`` composes one from parts (see
    ``conclave_env.defense.compose.ComposedDefense``), e.g. CONClave's protocol with
    TruPercept's trust: ``Defense(auth="conclave", consensus="bosco", trust="trupercept")``.
    """

    name: str = "defense"

    def __new__(cls, *args, **kwargs):
        if cls is Defense:
            from conclave_env.defense.compose import ComposedDefense

            return ComposedDefense(*args, **kwargs)
        return super().__new__(cls)

    @abstractmethod
    def reset(self, participants: tuple[ParticipantInfo, ...], rng: np.random.Generator) -> None:
        """Start a new episode with these participants; all randomness comes from ``rng``."""

    @abstractmethod
    def run_round(self, round_input: RoundInput) -> Verdict:
        """Authenticate, agree on and score one round's reports."""
