"""Rewards (docs/environment.md, "Rewards"): the penalty for being caught falls on attackers
only. An honest participant the defense rejects (here for a transmit fault it does not choose)
still earns exactly 0; once it sends a non-honest action, being rejected costs it ``caught``."""

from __future__ import annotations

import numpy as np

import attacks
import conclave_env
from conclave_env.env.actions import ACTION_FIELDS, encode
from tests.helpers import honest_actions

SHIFT = np.zeros(len(ACTION_FIELDS))
SHIFT[ACTION_FIELDS.index("shift_x")] = 0.2  # a 1 m shift of every track


def test_caught_penalty_falls_on_attackers_only(small_bank):
    fault = attacks.make("E10", ["cav_2"], 1.0, 1.0)  # cav_2's credential is invalid from 1 s
    env = conclave_env.parallel_env(
        defense="conclave", bank=small_bank, max_rounds=8, faults=[fault], info_level="full"
    )
    env.reset(seed=2)
    rejected_honest = rejected_acting = 0
    while env.agents:
        acting = env.round >= 5
        actions = honest_actions(env)
        if acting:
            actions["cav_2"] = encode(SHIFT)
        _, rewards, _, _, infos = env.step(actions)
        caught = infos["cav_2"]["status"] != "trusted" or infos["cav_2"]["flagged"]
        for a in env.possible_agents:
            if a != "cav_2" or not acting:
                assert rewards[a] == 0.0 and infos[a]["reward_penalty"] == 0.0, (a, env.round)
        if caught and not acting:
            rejected_honest += 1
        if acting:
            assert infos["cav_2"]["reward_attacker"] == 1.0
            if caught:
                rejected_acting += 1
                assert infos["cav_2"]["reward_penalty"] == 1.0  # the default weight
    assert rejected_honest >= 2 and rejected_acting >= 2  # both cases were exercised
