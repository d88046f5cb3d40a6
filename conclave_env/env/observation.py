"""The observation schema: what each agent sees after a round (never the ground truth).

A float32 vector, every entry clipped to [-OBS_BOUND, OBS_BOUND]; with P participants and
K = ``observed_tracks``:

| slice              | content                                                               |
|--------------------|-----------------------------------------------------------------------|
| 0:3                | own believed x / 100 m, y / 100 m, heading / pi                        |
| 3                  | own speed / 20 m/s                                                     |
| 4                  | round / max_rounds                                                     |
| 5 : 5+P            | the defense's trust score of every participant (0 before a score)      |
| 5+P : 5+2P         | 1 where the defense flagged or rejected that participant, else 0       |
| 5+2P : 5+2P+5K     | own K nearest reported tracks: present, dx/100, dy/100, vx/20, vy/20   |
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from conclave_env.defense.base import Verdict
from conclave_env.report import SensingReport

OBS_BOUND = 10.0
TRACK_FEATURES = 5


def observation_size(n_participants: int, k_tracks: int) -> int:
    return 5 + 2 * n_participants + TRACK_FEATURES * k_tracks


def observation_space(n_participants: int, k_tracks: int) -> spaces.Box:
    n = observation_size(n_participants, k_tracks)
    return spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(n,), dtype=np.float32)


def build_observations(
    names: tuple[str, ...],
    reports: dict[str, SensingReport],
    verdict: Verdict | None,
    progress: float,
    k_tracks: int,
) -> dict[str, np.ndarray]:
    """Every agent's observation, vectorized over tracks."""
    n_p = len(names)
    trust = np.zeros(n_p)
    alarm = np.zeros(n_p)
    if verdict is not None:
        for i, name in enumerate(names):
            v = verdict.participants[name]
            trust[i] = v.trust if np.isfinite(v.trust) else 0.0
            alarm[i] = float(v.flagged or v.status != "trusted")
    out = {}
    for name in names:
        rep = reports.get(name)
        obs = np.zeros(observation_size(n_p, k_tracks))
        if rep is not None:
            obs[0:2] = rep.pose[0:2] / 100.0
            obs[2] = rep.pose[2] / np.pi
            obs[3] = rep.speed / 20.0
            rel = rep.tracks.position - rep.pose[0:2]
            order = np.argsort(np.hypot(rel[:, 0], rel[:, 1]), kind="stable")[:k_tracks]
            feats = np.column_stack(
                [np.ones(len(order)), rel[order] / 100.0, rep.tracks.velocity[order] / 20.0]
            )
            start = 5 + 2 * n_p
            obs[start : start + feats.size] = feats.ravel()
        obs[4] = progress
        obs[5 : 5 + n_p] = trust
        obs[5 + n_p : 5 + 2 * n_p] = alarm
        out[name] = np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)
    return out
