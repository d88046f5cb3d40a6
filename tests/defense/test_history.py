"""Trust outcomes shared by copies of one episode (conclave_env/defense/history.py): a copy
whose agreed reports match one already scored reads the outcome, and one that differs catches
up, so verdicts are those of an unshared run, bit for bit."""

from __future__ import annotations

import copy

import pytest

import attacks
import conclave_env
from conclave_env.defense.history import ROOT, TrustMemo
from tests.helpers import honest_actions


def _episode(bank, defense: str, memo: TrustMemo | None):
    env = conclave_env.parallel_env(defense=defense, bank=bank, max_rounds=80, info_level="full")
    env.defense.share_trust(memo)
    env.reset(seed=2)
    return env


def _run(env, rounds: int) -> list:
    zeros = honest_actions(env, env.possible_agents)
    out = []
    for _ in range(rounds):
        _, _, _, _, infos = env.step(zeros)
        v = env.unwrapped.last_round.verdict
        out.append(
            (
                repr(sorted((a, i["trust"], i["status"], i["reason"]) for a, i in infos.items())),
                v.fused.position.tobytes(),
                v.fused.covariance.tobytes(),
            )
        )
    return out


def _count(monkeypatch, defense) -> list:
    calls: list = []
    cls = type(defense.trust)
    original = cls.score

    def counting(self, *args):
        calls.append(args[0])
        return original(self, *args)

    monkeypatch.setattr(cls, "score", counting)
    return calls


@pytest.mark.parametrize("defense", ["conclave", "trupercept"])
def test_copies_read_matching_rounds_and_catch_up_where_they_differ(
    small_bank, monkeypatch, defense
):
    """Copies of a warmed-up episode: fault-free, two transmit faults (with CONClave both leave
    cav_1 out of the agreed reports: the second reads the first's outcomes), a sensing fault
    (E2, set after round 25 was sensed: that round still matches, the next ones differ). Each
    gives what the same copy gives without a memo."""
    plain = _episode(small_bank, defense, None)
    shared = _episode(small_bank, defense, TrustMemo())
    assert plain.defense.history is None and shared.defense.history == ROOT
    assert _run(plain, 25) == _run(shared, 25)
    assert shared.defense.history != ROOT
    faults = [None, ("E11", 1.0), ("E12", 1.0), ("E2", 5.0)]
    want = []
    for f in faults:
        env = copy.deepcopy(plain)
        if f:
            env.set_faults([attacks.make(f[0], ["cav_1"], f[1], 26.0)])
        want.append(_run(env, 15))
    calls = _count(monkeypatch, shared.defense)
    got = []
    for f in faults:
        env = copy.deepcopy(shared)
        if f:
            env.set_faults([attacks.make(f[0], ["cav_1"], f[1], 26.0)])
        got.append(_run(env, 15))
    assert got == want
    assert want[0] != want[3]  # the report fault changes the verdicts
    # the fault-free copy scores its 15 rounds; the others read what matches and catch up
    assert calls[:15] == list(range(25, 40))
    if defense == "conclave":
        assert len(calls) == 45  # E12: 15 read; E2: 1 read, then caught up
    else:
        assert len(calls) < 60  # at least the report fault's first round is read


def test_the_memo_is_shared_by_copies_and_forks(small_bank):
    memo = TrustMemo()
    env = _episode(small_bank, "conclave", memo)
    _run(env, 3)
    assert len(memo.outcomes) == 3
    assert copy.deepcopy(env).defense._memo is memo
    assert env.defense.fork()._memo is memo
    out = next(iter(memo.outcomes.values()))
    assert not out.fused.position.flags.writeable  # shared outcomes are read-only
