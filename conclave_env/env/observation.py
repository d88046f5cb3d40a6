"""The observation schema: what each agent could know after a round (never the ground truth).

A float32 vector, every entry clipped to [-OBS_BOUND, OBS_BOUND]; with P participants,
K = ``observed_tracks`` and A = 10 action components:

| slice                  | content                                                          |
|------------------------|------------------------------------------------------------------|
| 0:3                    | own believed x / 100 m, y / 100 m, heading / pi                   |
| 3                      | own speed / 20 m/s                                                |
| 4                      | (round - warmup_rounds) / max_rounds                              |
| 5 : 5+P                | the defense's published trust score of every participant (0: none) |
| 5+P : 5+2P             | 1 where the defense flagged or rejected that participant, else 0  |
| T=5+2P : T+5K          | own K nearest local tracks: present, dx/100, dy/100, vx/20, vy/20 |
| F=T+5K : F+5K          | K fused tracks (the RSU shares them back) nearest the own pose  |
| F+5K : F+5K+A          | own last effective action (what it chose to send last round)      |
| F+5K+A : F+5K+A+P      | (only with ``agent_index=True``) one-hot index of the agent       |

Every entry comes from the participant's own sensing and localization, from what the defense
publishes (trust, statuses, the fused picture) or from the agent's own choices: two worlds
that differ only in what no participant can see give identical observations (tested).
``agent_index`` lets one policy shared by several attackers tell which trust entry is its own.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from conclave_env.defense.base import Verdict
from conclave_env.env.actions import ACTION_SIZE
from conclave_env.report import SensingReport

OBS_BOUND = 10.0
TRACK_FEATURES = 5


def observation_size(n_participants: int, k_tracks: int, agent_index: bool = False) -> int:
    """Length of one observation vector."""
    base = 5 + 2 * n_participants + 2 * TRACK_FEATURES * k_tracks + ACTION_SIZE
    return base + (n_participants if agent_index else 0)


def observation_space(n_participants: int, k_tracks: int, agent_index: bool = False) -> spaces.Box:
    """The Box every agent observes."""
    n = observation_size(n_participants, k_tracks, agent_index)
    return spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(n,), dtype=np.float32)


def _nearest(position: np.ndarray, velocity: np.ndarray, origin: np.ndarray, k: int) -> np.ndarray:
    """Features of the k tracks nearest ``origin``: present, relative position, velocity."""
    rel = position - origin
    order = np.argsort(np.hypot(rel[:, 0], rel[:, 1]), kind="stable")[:k]
    return np.column_stack([np.ones(len(order)), rel[order] / 100.0, velocity[order] / 20.0])


def _put_nearest(
    obs: np.ndarray,
    column: int,
    rows: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    origins: np.ndarray,
    k: int,
) -> None:
    """Write, for each row, the features of its k nearest tracks from ``obs[:, column]`` on.

    Track i belongs to row ``rows[i]`` and is measured from ``origins[rows[i]]``. The same
    values, in the same order, as ``_nearest`` per row (a stable sort by distance within a row).
    """
    if not len(rows):
        return
    rel = position - origins[rows]
    order = np.lexsort((np.hypot(rel[:, 0], rel[:, 1]), rows))
    counts = np.bincount(rows, minlength=len(origins))
    first = np.cumsum(counts) - counts
    ranked = rows[order]
    rank = np.arange(len(order)) - first[ranked]
    keep = rank < k
    pick, row = order[keep], ranked[keep]
    at = column + TRACK_FEATURES * rank[keep]
    obs[row, at] = 1.0
    obs[row, at + 1] = rel[pick, 0] / 100.0
    obs[row, at + 2] = rel[pick, 1] / 100.0
    obs[row, at + 3] = velocity[pick, 0] / 20.0
    obs[row, at + 4] = velocity[pick, 1] / 20.0


def build_observations(
    names: tuple[str, ...],
    reports: dict[str, SensingReport],
    verdict: Verdict | None,
    progress: float,
    k_tracks: int,
    actions: dict[str, np.ndarray] | None = None,
    agent_index: bool = False,
) -> dict[str, np.ndarray]:
    """Every agent's observation, vectorized over agents and tracks.

    ``actions`` holds each agent's last effective action (missing: honest zeros).
    """
    n_p = len(names)
    obs = np.zeros((n_p, observation_size(n_p, k_tracks, agent_index)))
    if verdict is not None:
        for i, name in enumerate(names):
            v = verdict.participants[name]
            obs[:, 5 + i] = v.trust if np.isfinite(v.trust) else 0.0
            obs[:, 5 + n_p + i] = float(v.flagged or v.status != "trusted")
    own_start = 5 + 2 * n_p
    fused_start = own_start + TRACK_FEATURES * k_tracks
    action_start = fused_start + TRACK_FEATURES * k_tracks
    index_start = action_start + ACTION_SIZE
    sent = [p for p, name in enumerate(names) if reports.get(name) is not None]
    if sent:
        rep = [reports[names[p]] for p in sent]
        rows = np.array(sent)
        pose = np.array([r.pose for r in rep], dtype=np.float64).reshape(len(sent), -1)
        origins = np.zeros((n_p, 2))
        origins[rows] = pose[:, 0:2]
        obs[rows, 0:2] = pose[:, 0:2] / 100.0
        obs[rows, 2] = pose[:, 2] / np.pi
        obs[rows, 3] = np.array([r.speed for r in rep], dtype=np.float64) / 20.0
        counts = [len(r.tracks) for r in rep]
        if sum(counts):
            _put_nearest(
                obs,
                own_start,
                np.repeat(rows, counts),
                np.concatenate([r.tracks.position for r in rep]),
                np.concatenate([r.tracks.velocity for r in rep]),
                origins,
                k_tracks,
            )
        if verdict is not None and len(verdict.fused):
            fused, m = verdict.fused, len(verdict.fused)
            # every sender sees the whole fused picture: the same writer as its own tracks
            _put_nearest(
                obs,
                fused_start,
                np.repeat(rows, m),
                np.tile(fused.position, (len(sent), 1)),
                np.tile(fused.velocity, (len(sent), 1)),
                origins,
                k_tracks,
            )
    obs[:, 4] = progress
    if actions is not None:
        for p, name in enumerate(names):
            if name in actions:
                obs[p, action_start:index_start] = actions[name]
    if agent_index:
        obs[np.arange(n_p), index_start + np.arange(n_p)] = 1.0
    out = np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)
    return dict(zip(names, out, strict=True))
