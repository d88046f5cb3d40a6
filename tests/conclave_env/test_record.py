"""The public record of the last round agrees with what step() returned and cannot be rebound."""

from __future__ import annotations

import dataclasses

import pytest

import attacks
import conclave_env
from conclave_env.env.outcome import picture_error
from conclave_env.env.record import RoundRecord
from tests.helpers import honest_actions


def test_record_matches_the_step(small_bank):
    fault = attacks.make("E6", target="cav_1", severity=1.0, start=0.0)
    env = conclave_env.parallel_env(
        info_level="full", bank=small_bank, max_rounds=4, faults=[fault]
    )
    env.reset(seed=3)
    assert env.unwrapped.last_round is None
    for k in range(3):
        pending = env.unwrapped.pending_round
        _, _, _, _, infos = env.step(honest_actions(env))
        record = env.unwrapped.last_round
        assert isinstance(record, RoundRecord)
        assert record.round == k and record.time == infos["cav_0"]["time"]
        assert record.sensing is pending  # the round the step judged is the one sensed before
        # the report-stage insertion changed what cav_1 sent, not what it sensed
        assert len(record.sent["cav_1"].tracks) > len(record.sensing.reports["cav_1"].tracks)
        assert record.agreed.keys() <= record.sent.keys()
        again = picture_error(record.fused, record.truth.position[-1], record.seen)
        assert again == record.error
        assert infos["cav_0"]["picture"]["ghosts"] == record.error.ghosts
        for a, v in record.verdict.participants.items():
            assert infos[a]["flagged"] == v.flagged and infos[a]["status"] == v.status
    assert env.unwrapped.transcript() == record.transcript
    env.step({})
    assert env.unwrapped.pending_round is None  # the episode ended
    with pytest.raises(dataclasses.FrozenInstanceError):
        env.unwrapped.last_round.round = 0
