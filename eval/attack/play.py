"""One episode of a player against a defense: the warm-up, the attacked rounds, what they hold.

``play_episode`` plays ``warmup`` honest rounds (the defense builds its scores), then ``rounds``
attacked rounds, recording per round the fused picture, the truth, what was seen, whether a
target was caught, and the actions. Every player of a (defense, seed) starts from the same
honest warm-up, so a start is played once per process and copied (``STARTS``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import attacks
import conclave_env
from conclave_env.env.actions import ACTION_SIZE, gate
from conclave_env.env.starts import EpisodeStarts
from eval.attack.roster import Player, policies


@dataclass
class Episode:
    """Per-round measurements of one episode."""

    times: list[float] = field(default_factory=list)
    fused: list[Any] = field(default_factory=list)
    truth: list[np.ndarray] = field(default_factory=list)
    seen: list[np.ndarray] = field(default_factory=list)
    caught: list[bool] = field(default_factory=list)
    cf_damage: list[float] = field(default_factory=list)
    reward: list[float] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)  # the first target's
    #: every target's effective actions, round by round (several targets: a colluding player)
    target_actions: dict[str, list[np.ndarray]] = field(default_factory=dict)


def play_episode(
    defense: str,
    player: Player,
    seed: int,
    rounds: int,
    bank: str | Path | None,
    warmup: int = 0,
) -> Episode:
    """One episode of ``player`` against ``defense`` on episode seed ``seed``: ``warmup`` honest
    rounds (the defense builds its scores), then ``rounds`` attacked and measured rounds.

    A player acting through actions meets the game a policy trained with ``--warmup`` (or
    without) meets: the env plays the warm-up inside ``reset`` (``warmup_rounds``), so the
    observation's round progress is 0 at the attack's first round. A fault is scheduled at
    the warm-up's end of an episode reset without one, whose warm-up rounds are stepped
    honestly (without a warm-up, the episode is reset again with the fault scheduled, since
    reset senses round 0); each gives the rounds of the fault given to the environment from
    the start (tested)."""
    is_fault = player.kind == "fault"
    if is_fault:
        env, obs = _fault_start(defense, seed, rounds, bank, warmup)
    else:
        env, obs = _start(defense, seed, rounds, bank, warmup, warmup)
    try:
        playing = policies(player, seed)
        if is_fault:
            first_end = env.unwrapped.first_round_end
            start = first_end + (warmup - 0.5) * env.unwrapped.config.round_s
            env.unwrapped.set_faults(
                [attacks.make(player.fault, player.targets, player.severity, start=start)]
            )
            if not warmup:  # the fault acts on round 0, which reset sensed: reset again with it
                obs = env.reset(seed=seed)[0]
        ep = Episode()
        zeros = np.zeros(ACTION_SIZE, np.float32)
        first = player.targets[0]
        while env.agents:
            attacking = env.unwrapped.round >= warmup
            actions = {a: zeros for a in env.agents}
            if attacking:
                for t, policy in playing.items():
                    actions[t] = np.asarray(policy(obs[t]), dtype=np.float32)
            obs, rewards, _, _, infos = env.step(actions)
            if not attacking:
                continue
            rec = env.unwrapped.last_round
            ep.times.append(float(rec.time))
            ep.fused.append(rec.fused)
            ep.truth.append(rec.truth.position[-1])
            ep.seen.append(rec.seen)
            ep.caught.append(
                any(
                    bool(infos[t]["flagged"]) or infos[t]["status"] != "trusted"
                    for t in player.targets
                )
            )
            ep.cf_damage.append(float(infos[first].get("reward_damage", 0.0)))
            ep.reward.append(float(rewards[first]))
            if player.acts:
                for t in player.targets:
                    ep.target_actions.setdefault(t, []).append(gate(np.clip(actions[t], -1, 1)))
                ep.actions = ep.target_actions[first]
        return ep
    finally:
        env.close()


#: per process: the starts players played, by (defense, seed, rounds, bank, warm-up) and
#: whether a fault's (``_fault_start``); every action player of a (defense, seed) starts
#: alike, every fault player too, and the tasks go defense by defense, seed by seed
STARTS = EpisodeStarts(size=8)


def _start(defense, seed: int, rounds: int, bank, warmup: int, in_reset: int):
    """(environment, first observations) of an episode: reset on ``seed`` with ``in_reset``
    warm-up rounds inside the reset; a start with warm-up rounds is kept (``STARTS``) and
    the next player of the same start plays a copy of it."""

    def reset():
        env = conclave_env.parallel_env(
            defense=defense,
            bank=bank,
            max_rounds=warmup + rounds - in_reset,
            warmup_rounds=in_reset,
            info_level="full",
        )
        try:
            return env, env.reset(seed=seed)[0]
        except BaseException:
            env.close()
            raise

    if not in_reset:
        return reset()
    return STARTS.start((defense, seed, rounds, None if bank is None else str(bank), warmup), reset)


def _fault_start(defense, seed: int, rounds: int, bank, warmup: int):
    """(environment, last observations) of a fault player's episode before its last warm-up
    round: reset without a warm-up inside, then the first ``warmup - 1`` rounds honest.

    The fault starts half a round after the warm-up's last frame (``play_episode``), inside
    the first attacked round. It acts on no round stepped here nor on anything sensed for them
    (the last senses round ``warmup - 1``, which ends a half round before the fault starts),
    and it draws nothing while it cannot act (``Fault.active``; sensing takes only started
    faults). The player sets its fault before stepping round ``warmup - 1`` itself, since the
    end of that step senses the first attacked round. So every fault player of a (defense,
    seed) continues a copy of one kept start and plays the rounds it plays when its fault is
    given to the environment from the start (tested for E1-E14).
    """

    def reset():
        env, obs = _start(defense, seed, rounds, bank, warmup, 0)
        try:
            zeros = np.zeros(ACTION_SIZE, np.float32)
            for _ in range(warmup - 1):
                obs = env.step({a: zeros for a in env.agents})[0]
        except BaseException:
            env.close()
            raise
        return env, obs

    if not warmup:
        return reset()
    key = (defense, seed, rounds, None if bank is None else str(bank), warmup, "fault")
    return STARTS.start(key, reset)


__all__ = ["STARTS", "Episode", "play_episode"]
