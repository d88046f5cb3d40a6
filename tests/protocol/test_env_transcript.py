"""The environment exposes the last round's wire log, and it decodes."""

from __future__ import annotations

import numpy as np

import conclave_env
from conclave_env.protocol import decode


def test_transcript_of_the_last_round(small_bank):
    env = conclave_env.parallel_env(defense="conclave", bank=small_bank, max_rounds=5)
    env.reset(seed=0)
    assert env.unwrapped.transcript() == []
    for _ in range(3):
        env.step({a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents})
    log = env.unwrapped.transcript()
    assert log and all(r == 2 for r, _, _, _ in log)  # the last round only
    senders = {s for _, s, _, _ in log}
    assert set(env.possible_agents) <= senders
    for _, _, _, data in log:
        assert isinstance(data, bytes)
        decode(data)  # every frame on the wire is well formed
