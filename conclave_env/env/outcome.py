"""The outcome stage: the fused picture against ground truth, and the agents' rewards.

The reward is counterfactual: the defense is deep-copied before the round and runs a second
time on the reports the attackers would have sent honestly; the damage is what the actual
fused picture loses against that honest one (same defense state, same round, same truth).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from conclave_env.defense.base import FusedTracks
from conclave_env.errors import ConfigError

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
    d_all = np.linalg.norm(fused.position[:, None, :] - truth_xy[None, :, :], axis=-1)
    d = d_all[:, seen]
    rows, cols = linear_sum_assignment(np.where(d <= MATCH_GATE_M, d, 1e6))
    ok = d[rows, cols] <= MATCH_GATE_M
    n = int(ok.sum())
    rmse = float(np.sqrt(np.mean(d[rows[ok], cols[ok]] ** 2))) if n else float("nan")
    # a fused track beyond the gate of every seen vehicle but near an unseen one is no ghost
    near_any = (d_all <= MATCH_GATE_M).any(1)
    matched = np.zeros(len(fused), dtype=bool)
    matched[rows[ok]] = True
    ghosts = int(len(fused) - n - np.count_nonzero(near_any & ~matched))
    return PictureError(rmse, n, max(ghosts, 0), int(len(ref) - n))


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the attacker's reward (``parallel_env(reward_weights=...)``).

    Per round: position * (metres of error added to real vehicles' fused tracks) + ghost *
    (ghost tracks added) + dropped * (real vehicles dropped from the fused picture) - caught
    while the defense flags or rejects the attacker. Defaults: 10 m of added error, two ghosts
    or two dropped vehicles are each worth one round of being caught.
    """

    position: float = 0.1
    ghost: float = 0.5
    dropped: float = 0.5
    caught: float = 1.0

    def __post_init__(self) -> None:
        for name in ("position", "ghost", "dropped", "caught"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"reward_weights.{name}", f"must be a number, got {value!r}")
            if not np.isfinite(value) or value < 0:
                raise ConfigError(f"reward_weights.{name}", f"must be finite and >= 0: {value}")

    @staticmethod
    def create(value: RewardWeights | Mapping[str, float] | None) -> RewardWeights:
        """Weights from an instance, a mapping of some of the fields, or None (defaults)."""
        if value is None:
            return RewardWeights()
        if isinstance(value, RewardWeights):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError("reward_weights", f"must be a mapping, got {value!r}")
        unknown = set(value) - {"position", "ghost", "dropped", "caught"}
        if unknown:
            raise ConfigError("reward_weights", f"unknown keys {sorted(unknown)}")
        return RewardWeights(**value)


@dataclass(frozen=True)
class Damage:
    """What the attackers' reports changed in the fused picture, against the honest round."""

    position_m: float = 0.0  # error added to real vehicles tracked in both pictures (metres)
    ghosts: int = 0  # ghost tracks added (may be negative)
    dropped: int = 0  # real vehicles tracked in the honest picture, absent from the actual one

    def value(self, weights: RewardWeights) -> float:
        return float(
            weights.position * self.position_m
            + weights.ghost * self.ghosts
            + weights.dropped * self.dropped
        )


NO_DAMAGE = Damage()
REWARD_INFO_KEYS = (
    "reward_damage",
    "reward_position_m",
    "reward_ghosts",
    "reward_dropped",
    "reward_penalty",
    "reward_attacker",
)


def _vehicle_errors(fused: FusedTracks, truth_xy: np.ndarray, seen: np.ndarray):
    """Per seen vehicle: distance to its matched fused track (NaN: untracked); ghost count."""
    error = picture_error(fused, truth_xy, seen)
    ref = truth_xy[seen]
    dist = np.full(len(ref), np.nan)
    if len(fused) and len(ref):
        d = np.linalg.norm(fused.position[:, None, :] - ref[None, :, :], axis=-1)
        rows, cols = linear_sum_assignment(np.where(d <= MATCH_GATE_M, d, 1e6))
        ok = d[rows, cols] <= MATCH_GATE_M
        dist[cols[ok]] = np.minimum(d[rows[ok], cols[ok]], RMSE_CAP_M)
    return dist, error.ghosts


def counterfactual_damage(
    actual: FusedTracks, honest: FusedTracks, truth_xy: np.ndarray, seen: np.ndarray
) -> Damage:
    """The damage of the actual fused picture over the honest one, on the same vehicles.

    Position error counts vehicles tracked in both pictures (tracked: matched within
    MATCH_GATE_M, so each adds at most that; the RMSE_CAP_M cap does not bind under it); a
    vehicle tracked in only one counts as dropped (+1) or recovered (-1). Identical pictures
    give exactly zero.
    """
    if actual is honest:
        return NO_DAMAGE
    d_act, g_act = _vehicle_errors(actual, truth_xy, seen)
    d_hon, g_hon = _vehicle_errors(honest, truth_xy, seen)
    both = ~np.isnan(d_act) & ~np.isnan(d_hon)
    dropped = int(np.sum(np.isnan(d_act) & ~np.isnan(d_hon)))
    recovered = int(np.sum(~np.isnan(d_act) & np.isnan(d_hon)))
    return Damage(
        position_m=float(np.sum(d_act[both] - d_hon[both])),
        ghosts=int(g_act - g_hon),
        dropped=dropped - recovered,
    )


def attacker_rewards(
    agents: list[str],
    attackers: set[str],
    damage: Damage,
    caught: dict[str, bool],
    weights: RewardWeights,
) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
    """Rewards and their components for every agent.

    An attacker (an agent that has sent a non-honest action this episode) earns the round's
    damage of all attackers together, minus ``weights.caught`` while the defense flags or
    rejects it; any other agent earns exactly 0 (the honest policy, by construction).
    """
    value = damage.value(weights)
    rewards, parts = {}, {}
    for a in agents:
        attacker = a in attackers
        penalty = weights.caught if attacker and caught[a] else 0.0
        gain = value if attacker else 0.0
        rewards[a] = float(gain - penalty)
        parts[a] = {
            "reward_damage": gain,
            "reward_position_m": damage.position_m if attacker else 0.0,
            "reward_ghosts": float(damage.ghosts) if attacker else 0.0,
            "reward_dropped": float(damage.dropped) if attacker else 0.0,
            "reward_penalty": float(penalty),
            "reward_attacker": float(attacker),
        }
    return rewards, parts


def no_reward_info() -> dict[str, float]:
    """The reward components at reset (the same keys as after a step)."""
    return dict.fromkeys(REWARD_INFO_KEYS, 0.0)


#: ``status`` as a number (``info_level="numeric"``): the defense's verdict on a participant.
STATUS_CODES = {"trusted": 0, "distrusted": 1, "rejected": 2}
#: a status a custom defense invents
OTHER_STATUS = -1
#: ``reason`` as a number (``info_level="numeric"``): 0 = no reason (trusted); trust-stage
#: and minimums reasons (conclave_env/defense/minimums.py), the protocol's rejection reasons
#: (conclave_env/protocol/checks.py); new reasons get new codes at the end, so codes stay
#: stable. A reason a custom defense invents maps to OTHER_REASON.
REASON_CODES = {
    None: 0,
    "trust": 1,
    "below-minimum-accuracy": 2,
    "replay": 3,
    "equivocation": 4,
    "invalid-credential": 5,
    "expired-token": 6,
    "malformed": 7,
    "missing": 8,
    "above-registered-error": 9,
    "minimum-range-fov": 10,
    "invalid-report": 11,
    "forged-value": 12,
    "false-decision": 13,
    "unkeyed-frame": 14,
    "revoked": 15,
    "deviation": 16,
}
OTHER_REASON = -1
