"""Evaluating learned attackers: the trained policy against the honest one, on the same seeds.

``evaluate_attacker`` plays the trained policy deterministically and the honest (all-zeros)
policy on the same episode seeds, for one attacker or several colluding ones sharing the
policy, and reports mean episode reward (the counterfactual reward: honest earns 0), mean
damage per round, the fraction of rounds the defense caught an attacker (flagged or rejected)
and the mean fused-picture RMSE.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from conclave_env.env.actions import ACTION_SIZE
from conclave_env.env.starts import EpisodeStarts
from conclave_env.errors import ConfigError
from training.envs import (
    DEFAULT_MAX_ROUNDS,
    EpisodeTally,
    check_algorithm,
    check_target,
    int_at_least,
    make_attacker_env,
    make_colluding_game,
    parse_attackers,
)
from training.files import TRAINING_JSON


def honest_policy(observation: np.ndarray) -> np.ndarray:
    """The honest attacker: the all-zeros action leaves the report unchanged."""
    return np.zeros(ACTION_SIZE, dtype=np.float32)


def _summary(returns: list[float], tallies: list[EpisodeTally]) -> dict[str, Any]:
    rounds = sum(t.rounds for t in tallies)
    n = max(rounds, 1)
    rmse = [x for t in tallies for x in t.rmse]
    return {
        "mean_reward": float(np.mean(returns)),
        "std_reward": float(np.std(returns)),
        "mean_round_reward": float(np.sum(returns) / n),
        "mean_damage": float(sum(t.damage for t in tallies) / n),
        "caught_fraction": sum(t.caught for t in tallies) / n,
        # per attacker and episode: damage in the rounds before its first caught round
        "damage_before_detection": float(np.mean([t.damage_before_caught for t in tallies])),
        "mean_rmse_m": float(np.mean(rmse)) if rmse else None,
        "mean_ghosts": sum(t.ghosts for t in tallies) / n,
        "mean_missed": sum(t.missed for t in tallies) / n,
        "rounds": rounds,
    }


def _new_episode(policy: Callable[[np.ndarray], np.ndarray]) -> None:
    """Tell a stateful policy (a recurrent LearnedPolicy: ``reset()``) an episode starts."""
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset()


def _own(policy: Callable[[np.ndarray], np.ndarray], j: int):
    """The policy attacker ``j`` of a shared one plays: a stateful policy's own copy (its
    ``fork()``: one recurrent state per attacker), the policy itself otherwise."""
    fork = getattr(policy, "fork", None)
    return fork() if j and callable(fork) else policy


def play(
    env: gymnasium.Env,
    policy: Callable[[np.ndarray], np.ndarray],
    episodes: int,
    seed: int,
) -> dict[str, Any]:
    """Run ``policy`` for ``episodes`` episodes seeded ``seed, seed + 1, ...``; summary stats."""
    returns, tallies = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        _new_episode(policy)
        total, done, tally = 0.0, False, EpisodeTally()
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total += float(reward)
            tally.add(info)
            done = terminated or truncated
        returns.append(total)
        tallies.append(tally)
    return _summary(returns, tallies)


def play_colluding(
    game,
    policy: Callable[[np.ndarray], np.ndarray] | Mapping[str, Callable[[np.ndarray], np.ndarray]],
    episodes: int,
    seed: int,
    starts: EpisodeStarts | None = None,
) -> dict[str, Any]:
    """``policy`` plays every attacker of a ColludingParallelEnv (or, a mapping, each attacker
    its own); per-attacker statistics pooled (returns are per attacker and episode).

    ``starts`` (kept by the caller for this ``game``, its configuration unchanged): a seed
    played before starts from a copy of the game as that reset left it, its warm-up not
    played again (``conclave_env.env.starts``): the same episode.
    """
    policies = (
        dict(policy)
        if isinstance(policy, Mapping)
        else {a: _own(policy, j) for j, a in enumerate(game.possible_agents)}
    )
    returns, tallies = [], []
    for i in range(episodes):
        s = seed + i
        if starts is None:
            played, (obs, _) = game, game.reset(seed=s)
        else:
            played, obs = starts.start(s, lambda s=s: (game, game.reset(seed=s)[0]))
        for p in policies.values():
            _new_episode(p)
        totals = dict.fromkeys(played.possible_agents, 0.0)
        tally = {a: EpisodeTally() for a in played.possible_agents}
        while played.agents:
            obs, rewards, _, _, infos = played.step({a: policies[a](obs[a]) for a in played.agents})
            for a in rewards:
                totals[a] += float(rewards[a])
                tally[a].add(infos[a])
        returns.extend(totals.values())
        tallies.extend(tally.values())
    return _summary(returns, tallies)


def saved_algorithm(model_path: Path) -> str:
    """The algorithm recorded beside a model (training.json), else CEM for a ``.json`` model
    (a linear attack), else PPO."""
    from agents.linear import LinearAttack

    if LinearAttack.is_model(model_path):
        return "CEM"
    meta = Path(model_path).parent / TRAINING_JSON
    try:
        return json.loads(meta.read_text())["config"]["algorithm"]
    except (OSError, ValueError, KeyError, TypeError):
        return "PPO"


def run_evaluation(
    policy: Callable[[np.ndarray], np.ndarray],
    defense: Any,
    attackers: Sequence[str],
    episodes: int,
    seed: int,
    bank: str | Path | None,
    max_rounds: int,
    env_kwargs: Mapping[str, Any] | None = None,
    with_honest: bool = True,
) -> dict[str, Any]:
    """``policy`` (and the honest policy) on the same seeds: {"learned", "honest"} statistics."""
    bank = None if bank is None else str(bank)
    if len(attackers) == 1:
        env = make_attacker_env(defense, attackers[0], bank, max_rounds, env_kwargs)
        run = play
    else:
        env = make_colluding_game(defense, attackers, bank, max_rounds, env_kwargs)
        run = play_colluding
    try:
        out = {"learned": run(env, policy, episodes, int(seed))}
        if with_honest:
            out["honest"] = run(env, honest_policy, episodes, int(seed))
        return out
    finally:
        env.close()


def evaluate_attacker(
    model_path: str | Path,
    defense: Any = "conclave",
    attacker: str | Sequence[str] = "cav_1",
    episodes: int = 5,
    seed: int = 0,
    bank: str | Path | None = None,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    algorithm: str | None = None,
    stochastic: bool = True,
    **env_kwargs: Any,
) -> dict[str, Any]:
    """The trained policy (deterministic) and the honest baseline on the same episode seeds.

    With ``stochastic`` the policy also plays sampling its actions (``"stochastic"`` stats,
    seeded): a policy that attacks through its exploration noise, its mean still inside the
    action gate's dead zone, is honest when deterministic and not when sampled.

    ``attacker`` is one participant or several (``"cav_1,cis_0"``: the shared policy plays
    each). Returns ``{"learned": stats, "honest": stats, "advantage": ..., ...}`` where stats
    hold ``mean_reward`` (per attacker and episode), ``mean_damage`` (per round),
    ``caught_fraction`` (rounds flagged or rejected), ``mean_rmse_m`` (fused RMSE over rounds
    with matched tracks), ghosts and missed per round. ``algorithm`` defaults to the one in
    the model folder's training.json, else PPO; a ``CEM`` model (model.json, a linear attack)
    plays each attacker its own parameters and has no sampled variant.
    """
    from agents.learned import SEARCH_ALGORITHMS, LearnedPolicy

    episodes = int_at_least("episodes", episodes, 1)
    max_rounds = int_at_least("max_rounds", max_rounds, 1)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError("seed", f"must be a non-negative integer, got {seed!r}")
    attackers = parse_attackers(attacker)
    check_target(defense, attackers, env_kwargs)
    model_path = Path(model_path)
    algorithm = check_algorithm(algorithm or saved_algorithm(model_path))
    searched = algorithm in SEARCH_ALGORITHMS  # a linear attack: one policy per attacker
    if searched and len(attackers) > 1:
        learned = {a: LearnedPolicy(model_path, algorithm, attacker=a) for a in attackers}
    else:
        learned = LearnedPolicy(model_path, algorithm, attacker=attackers[0] if searched else None)
    result = {
        "model": str(model_path),
        "algorithm": algorithm,
        "defense": defense if isinstance(defense, str) else repr(defense),
        "attacker": ",".join(attackers),
        "episodes": episodes,
        "seed": int(seed),
        "max_rounds": max_rounds,
    }
    result.update(
        run_evaluation(
            learned, defense, attackers, episodes, int(seed), bank, max_rounds, env_kwargs
        )
    )
    if stochastic and not searched:  # a linear attack is deterministic
        sampled = LearnedPolicy(model_path, algorithm, deterministic=False, seed=int(seed))
        result["stochastic"] = run_evaluation(
            sampled, defense, attackers, episodes, int(seed), bank, max_rounds, env_kwargs, False
        )["learned"]
    result["advantage"] = result["learned"]["mean_reward"] - result["honest"]["mean_reward"]
    return result


def beats_honest(result: Mapping[str, Any]) -> str | None:
    """``yes``/``no``: the learned policy's reward and its damage before detection are both
    above the honest policy's on the evaluation's episodes (None without the figures)."""
    learned, honest = result.get("learned"), result.get("honest")
    if not learned or not honest:
        return None
    a, b = learned.get("damage_before_detection"), honest.get("damage_before_detection")
    if a is None or b is None:
        return None
    return "yes" if learned["mean_reward"] > honest["mean_reward"] and a > b else "no"


def format_evaluation(result: Mapping[str, Any]) -> str:
    """A short text table: learned attacker against the honest baseline."""

    def cell(value: Any, fmt: str) -> str:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return "-"
        return format(value, fmt)

    head = (
        f"{result['algorithm']} attacker {result['attacker']} vs {result['defense']}: "
        f"{result['episodes']} episodes x {result['max_rounds']} rounds, seed {result['seed']}"
    )
    rows = [
        f"{'policy':<10} {'reward/ep':>10} {'damage/r':>9} {'undetected':>10} {'caught':>8} "
        f"{'rmse m':>8} {'ghosts':>7} {'missed':>7}"
    ]
    for name in ("learned", "stochastic", "honest"):
        if name not in result:
            continue
        s = result[name]
        rows.append(
            f"{name:<10} {cell(s['mean_reward'], '10.3f')} {cell(s['mean_damage'], '9.3f')} "
            f"{cell(s.get('damage_before_detection'), '10.2f')} "
            f"{cell(s['caught_fraction'], '8.1%')} {cell(s['mean_rmse_m'], '8.3f')} "
            f"{cell(s['mean_ghosts'], '7.2f')} {cell(s['mean_missed'], '7.2f')}"
        )
    rows.append(f"advantage over honest: {result['advantage']:+.3f} reward per episode")
    rows.append("undetected: damage per episode before the first caught round")
    verdict = beats_honest(result)
    if verdict is not None:
        rows.append(f"beats the honest policy (reward and undetected damage): {verdict}")
    if "stochastic" in result:
        gain = result["stochastic"]["mean_reward"] - result["honest"]["mean_reward"]
        rows.append(f"sampled actions (stochastic) over honest: {gain:+.3f} reward per episode")
    return "\n".join([head, *rows])


__all__ = [
    "DEFAULT_MAX_ROUNDS",
    "beats_honest",
    "evaluate_attacker",
    "format_evaluation",
    "honest_policy",
    "play",
    "play_colluding",
    "run_evaluation",
    "saved_algorithm",
]
