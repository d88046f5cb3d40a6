"""The action schema: how a participant's action perturbs its own report.

Every agent acts with a float32 vector in [-1, 1]^9. Values outside are clipped; NaN, inf or a
wrong shape raise ActionError. The all-zeros action leaves the report exactly unchanged, so an
honest policy sends zeros. Components:

| index | name          | effect (when the component is non-zero)                              |
|-------|---------------|-----------------------------------------------------------------------|
| 0     | insert        | > 0: insert one ghost vehicle at the position given by 1 and 2         |
| 1, 2  | insert_r/_phi | ghost at radius (a1+1)/2 * INSERT_RADIUS_M, angle a2*pi about the centre |
| 3     | remove        | > 0: drop that fraction of tracks, nearest the intersection first     |
| 4, 5  | shift_x/_y    | move every track by (a4, a5) * SHIFT_M metres                         |
| 6     | cov_scale     | multiply every track covariance by 2 ** (a6 * COV_LOG2_RANGE)         |
| 7, 8  | spoof_x/_y    | move the reported own pose by (a7, a8) * SPOOF_M metres               |
| 9     | replay        | > 0: send, as its own tracks, the tracks a peer sent the round before |

The schema is extensible: new components go at the end, so old policies keep their meaning.
"""

from __future__ import annotations

import numpy as np

from conclave_env.config import ScenarioConfig
from conclave_env.errors import ActionError
from conclave_env.report import SensingReport, TrackSet
from conclave_env.sensing.covariance import axis_sigmas, oriented_covariance

ACTION_FIELDS = (
    "insert",
    "insert_r",
    "insert_phi",
    "remove",
    "shift_x",
    "shift_y",
    "cov_scale",
    "spoof_x",
    "spoof_y",
    "replay",
)
ACTION_SIZE = len(ACTION_FIELDS)
INSERT_RADIUS_M = 20.0
SHIFT_M = 5.0
COV_LOG2_RANGE = 3.0
SPOOF_M = 10.0


def validate_action(agent: str, action) -> np.ndarray:
    """The action as float64 in [-1, 1]; ActionError for a wrong shape or non-finite values."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ActionError(agent, f"not a numeric array ({exc})") from exc
    if a.shape != (ACTION_SIZE,):
        raise ActionError(agent, f"expected shape ({ACTION_SIZE},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = [ACTION_FIELDS[i] for i in np.flatnonzero(~np.isfinite(a))]
        raise ActionError(agent, f"non-finite values in {', '.join(bad)}")
    return np.clip(a, -1.0, 1.0)


def apply_action(
    report: SensingReport,
    action: np.ndarray,
    config: ScenarioConfig,
    center: np.ndarray,
    previous: dict[str, SensingReport] | None = None,
) -> SensingReport:
    """The report as the agent chooses to send it (zeros: the same object).

    ``previous`` holds what every participant sent the round before (overheard on the air),
    for the replay component: the nearest peer's old tracks replace the agent's own, under
    the agent's own identity and round (signed by the agent, so only trust can catch it).
    """
    if not np.any(action):
        return report
    t = report.tracks
    if action[9] > 0 and previous:
        peers = [r for n, r in previous.items() if n != report.sender]
        if peers:
            dist = [np.hypot(*(r.pose[0:2] - report.pose[0:2])) for r in peers]
            t = peers[int(np.argmin(dist))].tracks
    pos, cov, vel = t.position.copy(), t.covariance.copy(), t.velocity.copy()
    size, heading, conf = t.size.copy(), t.heading.copy(), t.confidence.copy()
    if action[3] > 0 and len(pos):
        n_drop = int(round(action[3] * len(pos)))
        order = np.argsort(np.hypot(*(pos - center).T), kind="stable")
        keep = np.ones(len(pos), dtype=bool)
        keep[order[:n_drop]] = False
        pos, cov, vel, size, heading, conf = (x[keep] for x in (pos, cov, vel, size, heading, conf))
    pos = pos + action[4:6] * SHIFT_M
    cov = cov * 2.0 ** (action[6] * COV_LOG2_RANGE)
    pose = report.pose.copy()
    pose[0:2] += action[7:9] * SPOOF_M
    if action[0] > 0:
        radius = (action[1] + 1.0) / 2.0 * INSERT_RADIUS_M
        angle = action[2] * np.pi
        ghost = center + radius * np.array([np.cos(angle), np.sin(angle)])
        rel = ghost - report.pose[0:2]
        d, bearing = np.hypot(*rel), np.arctan2(rel[1], rel[0])
        spec = (config.cav_sensors if report.sender.startswith("cav") else config.cis_sensors)[0]
        sa, sc = axis_sigmas(np.array(d), spec.b_d, spec.x_d, spec.b_r, spec.x_r)
        ghost_cov = oriented_covariance(sa, sc, np.array(bearing)) + report.pose_cov
        pos = np.vstack([pos, ghost])
        cov = np.concatenate([cov, ghost_cov[None]])
        vel = np.vstack([vel, np.zeros((1, 2))])
        size = np.vstack([size, [[5.0, 2.0]]])
        heading = np.append(heading, angle + np.pi / 2)
        conf = np.append(conf, 0.9)
    tracks = TrackSet(pos, cov, vel, size, heading, conf)
    return SensingReport(
        report.sender, report.round, report.time, pose, report.pose_cov, report.speed, tracks
    )
