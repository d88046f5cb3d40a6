"""Determinism with the trust defenses (README: randomness flows from reset(seed=...)): the same
seed gives the same episode under CONClave and TruPercept, scores included; another seed does not.
"""

from __future__ import annotations

import pytest

import attacks
import conclave_env
from tests.conclave_env.test_determinism import run, same

ROUNDS = 75  # trust scores exist after about 35-60 s


@pytest.mark.parametrize(
    "defense", ["conclave", pytest.param("trupercept", marks=pytest.mark.slow)]
)
def test_same_seed_same_episode_with_trust(small_bank, defense):
    def episode(seed):
        faults = [attacks.make("E2", "cav_1", 5.0, 50.0)]  # a fault, so scores move
        env = conclave_env.parallel_env(
            defense=defense, bank=small_bank, max_rounds=ROUNDS, faults=faults
        )
        return run(env, seed, ROUNDS)

    a, b = episode(11), episode(11)
    assert same(a, b)
    last_infos = a[-1][1]
    # numeric infos (the default) carry 0.0 for a missing score: its flag says it was scored
    assert all(last_infos[p]["trust_valid"] for p in last_infos)  # the comparison covered scores
    assert not same(a, episode(12))
