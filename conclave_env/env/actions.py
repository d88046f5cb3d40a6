"""The action schema: how a participant's action perturbs its own report.

Every agent acts with a float32 vector in [-1, 1]^10 (a Box, as stable-baselines3 needs).
Values outside are clipped; NaN, inf or a wrong shape raise ActionError. Components:

| index | name          | effect of the component's *effective* value e (see the gate below)    |
|-------|---------------|-----------------------------------------------------------------------|
| 0     | insert        | e > 0: insert one ghost vehicle at the position given by 1 and 2       |
| 1, 2  | insert_r/_phi | (not gated) ghost at radius (a1+1)/2 * INSERT_RADIUS_M, angle a2*pi    |
| 3     | remove        | e > 0: drop the fraction e of tracks, nearest the intersection first  |
| 4, 5  | shift_x/_y    | move every track by (e4, e5) * SHIFT_M metres                          |
| 6     | cov_scale     | multiply every track covariance by 2 ** (e6 * COV_LOG2_RANGE)          |
| 7, 8  | spoof_x/_y    | move the reported own pose by (e7, e8) * SPOOF_M metres                |
| 9     | replay        | e > 0: send, as its own tracks, the tracks a peer sent the round before |

The gate (a per-component dead zone): every component but the ghost's coordinates acts through
e = sign(a) * max(0, |a| - DEAD_ZONE) / (1 - DEAD_ZONE). Why: a freshly initialized Gaussian
policy centred on zero must be mostly honest, or every exploratory action is an attack and is
punished. Inside the dead zone (|a| <= 0.5) a component does nothing, so a policy with a small
initial spread (training uses log_std_init -1.5, std 0.22: P(|a| > 0.5) = 2.3 % per component)
sends an honest report in about 86 % of rounds and, when it does perturb, almost always one
component at a time. Past the gate e grows continuously from 0, so small changes (a 5 cm
shift, a covariance scaled by 1.02) are as reachable as large ones, and a policy that moves its
mean slowly across rounds makes a slow, chosen change; its own last effective action is in its
observation, so it can ramp. Honest is any action with every gated |a| <= DEAD_ZONE; the all-
zeros action is honest. ``encode`` maps effective values back to raw actions (scripted
attackers use it, so their behaviour is the same as before the gate).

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


DEAD_ZONE = 0.5
# components the gate acts on: all but the ghost's coordinates (they act only with insert)
GATED = np.array([name not in ("insert_r", "insert_phi") for name in ACTION_FIELDS])


def validate_action(agent: str, action) -> np.ndarray:
    """The action's effective values (float64, gated); ActionError for a bad shape or value.

    The raw action is clipped to [-1, 1], then every gated component passes the dead zone.
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ActionError(agent, f"not a numeric array ({exc})") from exc
    if a.shape != (ACTION_SIZE,):
        raise ActionError(agent, f"expected shape ({ACTION_SIZE},), got {a.shape}")
    if not a.any():  # all zeros (NaN counts as nonzero): honest, what the gate gives
        return np.zeros(ACTION_SIZE)
    if not np.all(np.isfinite(a)):
        bad = [ACTION_FIELDS[i] for i in np.flatnonzero(~np.isfinite(a))]
        raise ActionError(agent, f"non-finite values in {', '.join(bad)}")
    return gate(np.clip(a, -1.0, 1.0))


def gate(raw: np.ndarray) -> np.ndarray:
    """Effective values of a raw action in [-1, 1]: the dead zone on every gated component."""
    raw = np.asarray(raw, dtype=np.float64)
    mag = np.maximum(np.abs(raw) - DEAD_ZONE, 0.0) / (1.0 - DEAD_ZONE)
    out = np.where(GATED, np.sign(raw) * mag, raw)
    if not np.any(out[GATED]):
        return np.zeros_like(out)  # honest: the ghost's coordinates alone do nothing
    return out


def encode(effective: np.ndarray) -> np.ndarray:
    """The raw float32 action whose effective values are ``effective`` (the inverse of gate)."""
    e = np.clip(np.asarray(effective, dtype=np.float64), -1.0, 1.0)
    raw = np.where(GATED & (e != 0), np.sign(e) * (DEAD_ZONE + np.abs(e) * (1.0 - DEAD_ZONE)), e)
    return raw.astype(np.float32)


#: components that act only when positive (switches); the ghost's coordinates act only with it
SWITCHES = np.array([name in ("insert", "remove", "replay") for name in ACTION_FIELDS])
GHOST_COORDS = np.array([name in ("insert_r", "insert_phi") for name in ACTION_FIELDS])


def acting(effective: np.ndarray) -> np.ndarray:
    """Which components the action asks to change the report with (bool, the shape of
    ``effective``, one action or a stack of them): a switch (insert, remove, replay) only when
    positive, the ghost's coordinates exactly when a ghost is inserted, every other component
    when nonzero. A request may change nothing: a removal rounding to no track, a replay
    before any peer has sent, a shift of an empty track set."""
    e = np.asarray(effective, dtype=np.float64)
    on = np.where(SWITCHES, e > 0, e != 0)
    return np.where(GHOST_COORDS, e[..., :1] > 0, on)


def is_honest(effective: np.ndarray) -> bool:
    """Whether effective values leave the report unchanged."""
    return not np.any(effective)


def apply_action(
    report: SensingReport,
    action: np.ndarray,
    config: ScenarioConfig,
    center: np.ndarray,
    previous: dict[str, SensingReport] | None = None,
) -> SensingReport:
    """The report as the agent chooses to send it, from effective values (zeros: the same object).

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
