"""What an episode did: the results row, the summary per defense and player, the front.

Damage per round is the round's fused picture against the honest player's on the same seed and
defense (conclave_env/env/outcome.py, ``counterfactual_damage``, weighted by RewardWeights);
caught: the defense flagged or rejected a target that round. A row holds the mean damage, the
damage before the first detection, the caught fraction and the time to the first detection.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from conclave_env.env.actions import ACTION_FIELDS, acting
from conclave_env.env.outcome import RewardWeights, counterfactual_damage
from eval.attack.play import Episode
from eval.attack.roster import Player

RESULT_FIELDS = (
    "defense",
    "player",
    "kind",
    "fault",
    "severity",
    "targets",
    "seed",
    "rounds",
    "mean_damage",
    "damage_before_detection",
    "caught_fraction",
    "detected",
    "time_to_detection_s",
    "mean_cf_damage",
    "mean_reward",
)


def measure(
    ep: Episode, honest: Episode, weights: RewardWeights, player: Player, defense: str, seed: int
) -> dict[str, Any]:
    """One results row: the episode against the honest episode of the same seed."""
    damage = np.array(
        [
            counterfactual_damage(f, h, truth, seen).value(weights)
            for f, h, truth, seen in zip(ep.fused, honest.fused, ep.truth, ep.seen, strict=True)
        ]
    )
    caught = np.array(ep.caught)
    first = int(np.argmax(caught)) if caught.any() else len(caught)
    start = ep.times[0] - (ep.times[1] - ep.times[0] if len(ep.times) > 1 else 1.0)
    return {
        "defense": defense,
        "player": player.name,
        "kind": player.kind,
        "fault": player.fault or "",
        "severity": "" if player.severity is None else player.severity,
        "targets": ",".join(player.targets),
        "seed": seed,
        "rounds": len(damage),
        "mean_damage": float(damage.mean()),
        "damage_before_detection": float(damage[:first].sum()),
        "caught_fraction": float(caught.mean()),
        "detected": bool(caught.any()),
        "time_to_detection_s": float(ep.times[first] - start) if caught.any() else None,
        "mean_cf_damage": float(np.mean(ep.cf_damage)),
        "mean_reward": float(np.mean(ep.reward)),
    }


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points (caught fraction, damage) no other point beats: caught no more
    often and at least as much damage, strictly better in one."""
    out = []
    for i, (c, d) in enumerate(points):
        beaten = any(
            (c2 <= c and d2 >= d) and (c2 < c or d2 > d)
            for j, (c2, d2) in enumerate(points)
            if j != i
        )
        if not beaten:
            out.append(i)
    return out


def _mean(values: list) -> float | None:
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(vals)) if vals else None


def summarize(rows: list[dict], actions: dict[str, dict]) -> dict[str, Any]:
    """Per defense and player: means over seeds; the Pareto front per defense."""
    out: dict[str, Any] = {"defenses": {}, "actions": actions}
    for defense in dict.fromkeys(r["defense"] for r in rows):
        block = {}
        for name in dict.fromkeys(r["player"] for r in rows if r["defense"] == defense):
            rs = [r for r in rows if r["defense"] == defense and r["player"] == name]
            block[name] = {
                "kind": rs[0]["kind"],
                "episodes": len(rs),
                "mean_damage": _mean([r["mean_damage"] for r in rs]),
                "damage_before_detection": _mean([r["damage_before_detection"] for r in rs]),
                "caught_fraction": _mean([r["caught_fraction"] for r in rs]),
                "detected_fraction": _mean([float(r["detected"]) for r in rs]),
                "time_to_detection_s": _mean([r["time_to_detection_s"] for r in rs]),
                "mean_reward": _mean([r["mean_reward"] for r in rs]),
            }
        names = list(block)
        points = [(block[n]["caught_fraction"], block[n]["mean_damage"]) for n in names]
        front = pareto_front(points)
        for i, n in enumerate(names):
            block[n]["pareto"] = i in front
        out["defenses"][defense] = block
    return out


def by_target(player: Player, ep: Episode) -> list[tuple[str, Episode]]:
    """What each target of ``player`` did: the player's name for one target; for several,
    ``<player>.<target>`` each (a colluding player's attackers act differently)."""
    if len(player.targets) == 1:
        return [(player.name, ep)]
    return [(f"{player.name}.{t}", Episode(actions=ep.target_actions[t])) for t in player.targets]


def action_stats(episodes: list[Episode]) -> dict[str, Any]:
    """Per effective action component over ``episodes``: how often it acts and how much."""
    acts = np.concatenate([np.array(e.actions) for e in episodes if e.actions])
    on = acting(acts)  # a component counts where it changes the report
    return {
        name: {
            "active_fraction": float(np.mean(on[:, i])),
            "mean_effective": float(np.mean(acts[:, i])),  # over every round, as recorded
            "mean_abs_when_active": float(np.mean(np.abs(acts[on[:, i], i])))
            if np.any(on[:, i])
            else 0.0,
        }
        for i, name in enumerate(ACTION_FIELDS)
    }


__all__ = [
    "RESULT_FIELDS",
    "action_stats",
    "by_target",
    "measure",
    "pareto_front",
    "summarize",
]
