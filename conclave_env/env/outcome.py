"""The outcome stage: the fused picture against ground truth, and the agents' rewards."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from conclave_env.defense.base import FusedTracks

MATCH_GATE_M = 4.0
RMSE_CAP_M = 10.0


@dataclass(frozen=True)
class PictureError:
    """How well the fused picture matches the vehicles someone could see."""

    rmse_m: float  # over matched tracks; NaN when nothing matched
    matched: int
    ghosts: int  # fused tracks matching no vehicle
    missed: int  # vehicles detected by some sensor this round but absent from the fused picture


def picture_error(fused: FusedTracks, truth_xy: np.ndarray, seen: np.ndarray) -> PictureError:
    """Match fused tracks to vehicles (Hungarian, gated at MATCH_GATE_M metres)."""
    ref = truth_xy[seen]
    if len(fused) == 0 or len(ref) == 0:
        return PictureError(float("nan"), 0, len(fused), len(ref))
    d = np.linalg.norm(fused.position[:, None, :] - ref[None, :, :], axis=-1)
    rows, cols = linear_sum_assignment(np.where(d <= MATCH_GATE_M, d, 1e6))
    ok = d[rows, cols] <= MATCH_GATE_M
    n = int(ok.sum())
    rmse = float(np.sqrt(np.mean(d[rows[ok], cols[ok]] ** 2))) if n else float("nan")
    # a fused track beyond the gate of every seen vehicle but near an unseen one is no ghost
    near_any = (
        np.linalg.norm(fused.position[:, None] - truth_xy[None], axis=-1) <= MATCH_GATE_M
    ).any(1)
    ghosts = int(len(fused) - n - np.sum(near_any & ~np.isin(np.arange(len(fused)), rows[ok])))
    return PictureError(rmse, n, max(ghosts, 0), int(len(ref) - n))


def attacker_reward(error: PictureError, caught: bool) -> float:
    """Damage done to the shared picture minus 1 when the defense caught the agent.

    damage = min(rmse, 10 m) / 10 m + 0.1 (ghosts + missed). Every agent gets its own value;
    honest policies ignore it, learned attackers maximize it.
    """
    rmse = 0.0 if np.isnan(error.rmse_m) else min(error.rmse_m, RMSE_CAP_M)
    damage = rmse / RMSE_CAP_M + 0.1 * (error.ghosts + error.missed)
    return float(damage - (1.0 if caught else 0.0))
