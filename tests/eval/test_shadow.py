"""The shared no-trust fusion (eval/shadow.py) gives what fusing every round gives, fuses a
history once per unit, and tells any change of what NoTrust reads from no change."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import conclave_env
from conclave_env.defense.history import extend as chain
from conclave_env.defense.trust_base import NoTrust
from conclave_env.env.outcome import picture_error
from eval.shadow import Shadow, ShadowCache
from tests.helpers import honest_actions


@pytest.fixture(scope="module")
def rounds(small_bank):
    """40 seeded CONClave rounds: (round, time, agreed, truth, seen) each."""
    env = conclave_env.parallel_env(defense="conclave", bank=small_bank, max_rounds=45)
    env.reset(seed=4)
    zeros = honest_actions(env, env.possible_agents)
    out = []
    for _ in range(40):
        env.step(zeros)
        r = env.unwrapped.last_round
        out.append((r.round, r.time, r.agreed, r.truth.position[-1], r.seen))
    participants = env.config.participants()
    env.close()
    return participants, out


def _reference(participants, history) -> list:
    fusion = NoTrust()
    fusion.reset(tuple(participants), np.random.default_rng(0))
    return [
        picture_error(fusion.score(rnd, t, agreed).fused, truth, seen).rmse_m
        for rnd, t, agreed, truth, seen in history
    ]


def _diverted(history, at: int) -> list:
    """The history with one participant's report missing from round ``at`` on."""
    out = list(history)
    for k in range(at, len(out)):
        rnd, t, agreed, truth, seen = out[k]
        out[k] = (rnd, t, {n: r for n, r in agreed.items() if n != "cav_2"}, truth, seen)
    return out


def _count_scores(monkeypatch) -> list:
    calls: list = []
    original = NoTrust.score

    def counting(self, *args):
        calls.append(1)
        return original(self, *args)

    monkeypatch.setattr(NoTrust, "score", counting)
    return calls


def test_shared_histories_are_read_and_diverging_ones_fused(rounds, monkeypatch):
    participants, a = rounds
    b = _diverted(a, 25)
    want_a, want_b = _reference(participants, a), _reference(participants, b)
    assert want_a[25:] != want_b[25:]  # the diversion changes the picture
    calls = _count_scores(monkeypatch)
    cache = ShadowCache()
    first = Shadow(cache, participants)
    assert [first.rmse(*r) for r in a] == want_a and len(calls) == 40
    again = Shadow(cache, participants)
    assert [again.rmse(*r) for r in a] == want_a and len(calls) == 40  # read, not fused
    other = Shadow(cache, participants)
    assert [other.rmse(*r) for r in b] == want_b  # 25 read, then replayed and fused
    assert len(calls) == 40 + 25 + 15


def test_forks_continue_independently(rounds):
    participants, a = rounds
    b = _diverted(a, 12)
    want_a, want_b = _reference(participants, a), _reference(participants, b)
    cache = ShadowCache()
    base = Shadow(cache, participants)
    head = [base.rmse(*r) for r in a[:10]]
    fa, fb, fa2 = base.fork(), base.fork(), base.fork()
    assert head + [fb.rmse(*r) for r in b[10:]] == want_b
    assert head + [fa.rmse(*r) for r in a[10:]] == want_a
    assert head + [fa2.rmse(*r) for r in a[10:]] == want_a
    assert [base.rmse(*r) for r in a[10:]] == want_a[10:]  # the base itself was left as it was


def test_the_digest_tells_every_field_apart(rounds):
    _, a = rounds
    rnd, t, agreed, _, _ = a[5]
    name = next(n for n, r in agreed.items() if len(r.tracks))
    rep = agreed[name]
    base = chain(b"", rnd, t, agreed)
    assert chain(b"", rnd, t, dict(reversed(agreed.items()))) == base  # order does not matter

    def bump(x: np.ndarray) -> np.ndarray:
        y = x.copy()
        y.flat[0] = np.nextafter(y.flat[0], np.inf)
        return y

    tr = rep.tracks
    variants = [replace(rep, pose=bump(rep.pose)), replace(rep, pose_cov=bump(rep.pose_cov))]
    variants += [replace(rep, speed=np.nextafter(rep.speed, np.inf))]
    variants += [replace(rep, time=np.nextafter(rep.time, np.inf)), replace(rep, round=rnd + 1)]
    variants += [replace(rep, sender="someone")]
    for f in ("position", "covariance", "velocity", "size", "heading", "confidence"):
        variants.append(rep.with_tracks(replace(tr, **{f: bump(getattr(tr, f))})))
    variants.append(rep.with_tracks(tr.select(np.arange(len(tr) - 1))))
    variants.append(rep.with_tracks(replace(tr, heading=tr.heading.astype(np.float32))))
    digests = {chain(b"", rnd, t, {**agreed, name: v}) for v in variants}
    assert base not in digests and len(digests) == len(variants)
    assert chain(b"", rnd + 1, t, agreed) != base
    assert chain(b"", rnd, np.nextafter(t, np.inf), agreed) != base
    assert chain(b"x", rnd, t, agreed) != base  # the history before counts
    assert chain(b"", rnd, t, {n: r for n, r in agreed.items() if n != name}) != base
