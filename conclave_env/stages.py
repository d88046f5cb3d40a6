"""Stage hooks: where a fault or an attack attaches to the round's pipeline.

A fault is one transformation, attached to one stage, for one or several target participants,
with a severity and a start time (simulated seconds). The pipeline calls the hook of its stage
for every active fault; nothing downstream knows who is faulty. The default hooks are identities,
so a subclass overrides only the hook of its own stage.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from conclave_env.report import SensingReport


class Stage(StrEnum):
    """The pipeline stages of DESIGN.md, in data-flow order."""

    SENSE = "sense"
    LOCALIZE = "localize"
    LOCAL_FUSION = "local_fusion"
    REPORT = "report"
    TRANSMIT = "transmit"


@dataclass
class Fault:
    """Base class of faults and attacks. Subclasses set ``stage`` and override one hook."""

    fault_id: str
    target: tuple[str, ...]
    severity: float
    start: float
    stage = Stage.REPORT

    def active(self, agent: str, time: float) -> bool:
        """Whether the fault acts on ``agent`` at simulated time ``time``."""
        return agent in self.target and time >= self.start

    # --- sense: extra yaw (radians) of one sensor's extrinsics -------------------------------
    def sensor_yaw_offset(self, agent: str, sensor_kind: str) -> float:
        return 0.0

    # --- localize: factor on the true localization error's standard deviation ---------------
    def localization_scale(self, agent: str) -> float:
        return 1.0

    # --- local fusion: factor on the covariance a sensor's detections are fused with --------
    def fusion_covariance_scale(self, agent: str, sensor_kind: str) -> float:
        return 1.0

    # --- transmit, on a wire with no authentication (TruPercept, none) ----------------------
    def tamper_unauthenticated(
        self, report: SensingReport, previous: dict[str, SensingReport], round: int
    ) -> SensingReport | None:
        """What the target's report becomes on an unauthenticated wire (None: it never arrives).

        ``previous`` holds every participant's report of the previous round, as sent.
        """
        return report

    # --- report: transform the outgoing report ----------------------------------------------
    def tamper_report(
        self, report: SensingReport, rng: np.random.Generator, context: ReportContext
    ) -> SensingReport:
        return report


@dataclass(frozen=True)
class ReportContext:
    """What a report-stage fault may look at: the scene's geometry, never other reports."""

    intersection_center: np.ndarray  # (2,)
    intersection_radius: float  # metres: "in the intersection" means within this radius
    true_pose: np.ndarray  # (3,) the reporter's true pose (a spoofer knows where it is)
