"""The public record of the last judged round: what was sensed, sent, agreed, fused and scored.

Evaluation, benchmarks and tests read a round through ``env.unwrapped.last_round`` instead of
the environment's private attributes, so the environment may change how it keeps its state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from conclave_env.defense.base import FusedTracks, Verdict
from conclave_env.env.outcome import PictureError
from conclave_env.report import SensingReport
from conclave_env.scene.truth import TruthWindow
from conclave_env.sensing.pipeline import RoundSensing


@dataclass(frozen=True)
class RoundRecord:
    """One judged round, as the last ``step()`` left it. Read-only: do not mutate its arrays.

    Fields:
        round: index of the judged round (0 for the first ``step()`` after ``reset()``).
        time: simulated seconds at the end of the round (``infos[agent]["time"]``).
        sensing: what the sense, localize and local-fusion stages produced for the round:
            every participant's report before report-stage faults and actions, the raw
            detections, true and believed poses, who was on the map, and the truth window.
        sent: the report each participant on the map sent, after report-stage faults and its
            own action (participants off the map are absent). Replay attacks read it next round.
        verdict: the defense's word: per-participant trust, flag, status and reason, the fused
            tracks, the agreed reports and the wire transcript.
        error: the fused picture against ground truth (RMSE, matched, ghosts, missed).
        seen: (N,) bool over the truth window's vehicles: detected by some sensor this round and
            present at its end; the vehicles ``error`` is measured against.
    """

    round: int
    time: float
    sensing: RoundSensing
    sent: dict[str, SensingReport]
    verdict: Verdict
    error: PictureError
    seen: np.ndarray

    @property
    def truth(self) -> TruthWindow:
        """The round's ground truth frames (vehicles, poses, CAV columns)."""
        return self.sensing.window

    @property
    def agreed(self) -> dict[str, SensingReport]:
        """The reports the defense agreed on (the protocol's output, the trust stage's input)."""
        return self.verdict.agreed

    @property
    def fused(self) -> FusedTracks:
        """The defense's fused picture of the round."""
        return self.verdict.fused

    @property
    def transcript(self) -> Sequence[tuple[int, str, str, bytes]]:
        """The round's wire log: (round, sender, receiver, bytes) tuples."""
        return self.verdict.transcript
