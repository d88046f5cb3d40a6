"""Shared test helpers: the all-honest action dict and the episode loop."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np


def honest_actions(env, agents: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """The all-zero (honest) action of every agent: ``env.agents``, or ``agents`` if given."""
    names = env.agents if agents is None else agents
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in names}


def play(
    env,
    rounds: int | None = None,
    actions: Callable[[object], dict] = honest_actions,
) -> list[tuple]:
    """Step ``env`` (already reset) until its agents are gone, or for ``rounds`` steps, with
    ``actions(env)`` each step (all honest by default); returns every step's 5-tuple."""
    out = []
    while env.agents and (rounds is None or len(out) < rounds):
        out.append(env.step(actions(env)))
    return out


def attacker_episode_actions(policy, bank, rounds: int, seed: int = 3) -> np.ndarray:
    """The actions ``policy`` plays in one episode of cav_1's attacker env against CONClave."""
    from training.envs import make_attacker_env

    env = make_attacker_env("conclave", "cav_1", bank, rounds)
    obs, _ = env.reset(seed=seed)
    actions, done = [], False
    while not done:
        a = policy(obs)
        actions.append(a)
        obs, _, term, trunc, _ = env.step(a)
        done = term or trunc
    env.close()
    return np.array(actions)
