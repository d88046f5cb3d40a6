"""``SensingMemo``: copies of an episode that sense the same round read it once, with results
and random streams exactly those of sensing alone; any differing input is sensed anew."""

from __future__ import annotations

import copy
import pickle

import pytest

import attacks
import conclave_env
from conclave_env.sensing.memo import SensingMemo
from conclave_env.sensing.pipeline import SensingPipeline


def _episode(bank, defense, faults, memo, seed=4, rounds=30, sensing="imperfect"):
    env = conclave_env.parallel_env(
        bank=bank, defense=defense, max_rounds=rounds, faults=faults, sensing=sensing
    )
    env.unwrapped.share_sensing(memo)
    obs, infos = env.reset(seed=seed)
    out = [repr(sorted((k, v.tobytes()) for k, v in obs.items()))]
    while env.agents:
        obs, rewards, _, _, infos = env.step({})
        out.append(repr(sorted((k, v.tobytes()) for k, v in obs.items())) + repr(infos))
        out.append(repr(env.unwrapped.np_random.bit_generator.state))
    return out


def _faults(fid, severity, start):
    return [attacks.make(fid, ["cav_1"], severity, start)]


@pytest.mark.parametrize("sensing", ["imperfect", "ideal"])
@pytest.mark.parametrize(
    ("fid", "severity"),
    [
        ("E4", 0.5),
        pytest.param("E14", 5.0, marks=pytest.mark.slow),
        pytest.param("E2", 5.0, marks=pytest.mark.slow),
    ],
)
def test_two_defenses_share_every_round_and_get_what_they_get_alone(
    small_bank, fid, severity, sensing
):
    memo = SensingMemo()
    got = [
        _episode(small_bank, d, _faults(fid, severity, 8.0), memo, sensing=sensing)
        for d in ("conclave", "trupercept")
    ]
    want = [
        _episode(small_bank, d, _faults(fid, severity, 8.0), None, sensing=sensing)
        for d in ("conclave", "trupercept")
    ]
    assert got == want
    assert memo.hits == memo.misses == 30  # reset senses round 0, the last step none


def test_a_different_input_is_sensed_anew_and_the_streams_stay_exact(small_bank):
    """Same seed, a fault starting later: the rounds before it are shared, the later ones (a
    different fault state, then a different random stream) are computed, and everything is
    what each episode gives alone; another seed shares nothing."""
    memo = SensingMemo()
    a = _episode(small_bank, "conclave", _faults("E4", 0.5, 8.0), memo)
    b = _episode(small_bank, "trupercept", _faults("E4", 0.5, 15.0), memo)
    assert 0 < memo.hits < 31
    assert a == _episode(small_bank, "conclave", _faults("E4", 0.5, 8.0), None)
    assert b == _episode(small_bank, "trupercept", _faults("E4", 0.5, 15.0), None)
    hits = memo.hits
    _episode(small_bank, "conclave", _faults("E4", 0.5, 8.0), memo, seed=5)
    assert memo.hits == hits


def test_shared_sensing_is_read_only_and_the_memo_survives_copies_not_pickles(small_bank):
    memo = SensingMemo(size=8)
    env = conclave_env.parallel_env(bank=small_bank, defense="none", max_rounds=20)
    env.unwrapped.share_sensing(memo)
    env.reset(seed=1)
    for _ in range(12):
        env.step({})
    assert len(memo) == 8  # bounded: the least recently used went out
    pending = env.unwrapped.pending_round
    with pytest.raises(ValueError, match="read-only"):
        pending.reports["cav_0"].tracks.position[...] = 0.0
    with pytest.raises(ValueError, match="read-only"):
        pending.window.position[0, 0, 0] = 1.0
    twin = copy.deepcopy(env)
    assert twin.unwrapped._sense_memo is memo
    fresh = pickle.loads(pickle.dumps(memo))
    assert isinstance(fresh, SensingMemo) and len(fresh) == 0 and fresh.size == 8


def test_no_memo_senses_every_round(small_bank, monkeypatch):
    """Without a memo each episode senses its 5 rounds (reset senses round 0, the last step
    none); the same two episodes sharing a memo sense them once, the second reads all 5."""
    calls = []
    original = SensingPipeline._run
    monkeypatch.setattr(
        SensingPipeline, "_run", lambda s, *a: (calls.append(1), original(s, *a))[1]
    )
    alone = _episode(small_bank, "none", (), None, rounds=5)
    _episode(small_bank, "none", (), None, rounds=5)
    assert len(calls) == 10
    calls.clear()
    memo = SensingMemo()
    first = _episode(small_bank, "none", (), memo, rounds=5)
    assert len(calls) == 5 and memo.misses == 5 and memo.hits == 0
    second = _episode(small_bank, "none", (), memo, rounds=5)
    assert len(calls) == 5 and memo.hits == 5  # not one round sensed again
    assert first == second == alone


def test_a_fault_that_cannot_be_serialized_is_sensed_not_shared(small_bank):
    """A plug-in sensing fault holding something pickle refuses (a lambda): its rounds are
    sensed every time, never shared and never an error, with the results of sensing alone."""

    def episode(memo):
        fault = attacks.make("E2", ["cav_1"], 5.0, 8.0)
        fault.__dict__["hook"] = lambda x: x  # unpicklable
        return _episode(small_bank, "none", [fault], memo, rounds=16)

    memo = SensingMemo()
    first, second = episode(memo), episode(memo)
    assert first == second == episode(None)
    assert 0 < memo.hits < 16  # the rounds before the fault starts are shared
