"""``Defense.fork()`` (the counterfactual twin) gives what ``copy.deepcopy`` gives, and is
independent of the original: running the fork leaves the original's later verdicts unchanged."""

from __future__ import annotations

import copy

import pytest

import attacks
import conclave_env
from conclave_env.defense import Defense, RoundInput
from tests.helpers import honest_actions, play

DEFENSES = ("conclave", "trupercept", "none", "plain")


def _verdict(v) -> tuple:
    """Everything a Verdict says, in comparable form (floats by repr, arrays by bytes)."""
    parts = {n: (repr(p.trust), p.flagged, p.status, p.reason) for n, p in v.participants.items()}
    fused = tuple(a.tobytes() for a in (v.fused.position, v.fused.covariance, v.fused.velocity))
    agreed = {n: (r.pose.tobytes(), r.tracks.position.tobytes()) for n, r in v.agreed.items()}
    return parts, fused, agreed, [tuple(t) for t in v.transcript], v.agreement


def _without(reports: dict, name: str) -> dict:
    return {k: r for k, r in reports.items() if k != name}


@pytest.fixture(scope="module")
def recorded(small_bank):
    """Per defense: the defense just after reset, and 36 rounds of its inputs and verdicts
    (cav_0 replays a peer's previous-round data, so the transmit path and the wire memory
    take part)."""
    out = {}
    for name in DEFENSES:
        fault = attacks.make("E13", None, 1.0)
        env = conclave_env.parallel_env(
            bank=small_bank, defense=name, max_rounds=36, faults=[fault]
        )
        env.reset(seed=3)
        defense = env.unwrapped.defense
        start = copy.deepcopy(defense)
        inputs, verdicts = [], []
        run = defense.run_round

        def record(ri: RoundInput, run=run, inputs=inputs, verdicts=verdicts):
            inputs.append(ri)
            v = run(ri)
            verdicts.append(_verdict(v))
            return v

        defense.run_round = record
        play(env)
        out[name] = (start, inputs, verdicts)
    return out


@pytest.mark.parametrize("name", DEFENSES)
def test_fork_gives_the_deepcopy_verdicts_and_leaves_the_original_alone(recorded, name):
    start, inputs, verdicts = recorded[name]
    d = copy.deepcopy(start)
    assert isinstance(d, Defense)
    for ri in inputs[:20]:
        d.run_round(ri)
    fork, deep = d.fork(), copy.deepcopy(d)
    # the twin's rounds: the same inputs, and a counterfactual in which cav_0 is missing
    twin_inputs = [
        RoundInput(ri.round, ri.time, _without(ri.reports, "cav_2"), ri.faults) if i % 2 else ri
        for i, ri in enumerate(inputs[20:30])
    ]
    got = [_verdict(fork.run_round(ri)) for ri in twin_inputs]
    want = [_verdict(deep.run_round(ri)) for ri in twin_inputs]
    assert got == want
    # the original continues as it did without forks
    assert [_verdict(d.run_round(ri)) for ri in inputs[20:]] == verdicts[20:]


def test_a_fork_of_a_fresh_defense_works():
    d = conclave_env.defense.make_defense("conclave")
    assert type(d.fork()) is type(d)


def _hostile_episode(small_bank, monkeypatch, twin) -> list:
    """A conclave episode in which cav_1 sends signed hostile reports every round (seeded
    random actions) while cav_0 replays a peer: every round forks a twin (made by ``twin``),
    past the trust stage's warm-up. Returns each round's rewards, verdict and infos."""
    monkeypatch.setattr(Defense, "fork", twin)
    env = conclave_env.parallel_env(
        bank=small_bank,
        defense="conclave",
        max_rounds=36,
        faults=[attacks.make("E13", None, 1.0)],
    )
    env.reset(seed=11)
    space = env.action_space("cav_1")
    space.seed(5)
    out = []
    while env.agents:
        actions = honest_actions(env)
        actions["cav_1"] = space.sample()
        _, rewards, _, _, infos = env.step(actions)
        v = env.unwrapped.last_round.verdict
        out.append((rewards, _verdict(v), [infos[a] for a in sorted(infos)]))
    return out


def test_an_insiders_hostile_rounds_fork_as_deepcopy_does(small_bank, monkeypatch):
    """An insider's validly signed hostile reports (its own key, the protocol followed) run
    through env.step with the shared-part fork: every round's rewards (the counterfactual
    damage), verdicts and infos equal those of twins made by a plain deep copy."""
    got = _hostile_episode(small_bank, monkeypatch, Defense.fork)
    want = _hostile_episode(small_bank, monkeypatch, lambda d: copy.deepcopy(d))
    assert len(got) == 36
    assert repr(got) == repr(want)
    assert any(r["cav_1"] != 0.0 for r, _, _ in got)  # the attack does damage (a real twin)


def test_a_fork_shares_the_protocols_pure_caches_so_the_twin_reverifies_only_what_changed(
    recorded,
):
    """The counterfactual twin of a round re-sends the honest participants' unchanged messages:
    it shares the original's verification and link-key caches (pure functions, keyed by every
    input), so it verifies none of them again, and its verdicts stay those of a deep copy."""
    start, inputs, verdicts = recorded["conclave"]
    d = copy.deepcopy(start)
    for ri in inputs[:20]:
        d.run_round(ri)
    fork, deep = d.fork(), copy.deepcopy(d)
    for holder in ("verifier", "checker", "link_keys", "rsu"):
        kind = type(getattr(d.protocol, holder))
        for name in kind._SHALLOW + kind._FORK_SHARED:
            assert getattr(getattr(fork.protocol, holder), name) is getattr(
                getattr(d.protocol, holder), name
            )
            assert getattr(getattr(deep.protocol, holder), name) is not getattr(
                getattr(d.protocol, holder), name
            )
    assert "_macs" in type(d.protocol.link_keys)._FORK_SHARED
    assert "_expected_memo" in type(d.protocol.rsu)._SHALLOW
    # the last round's link table (read, never mutated) is shared too; a deep copy owns its own
    assert fork.protocol.link_table_cache is d.protocol.link_table_cache is not None
    assert deep.protocol.link_table_cache is not d.protocol.link_table_cache
    assert deep.protocol.link_table_cache[0] == d.protocol.link_table_cache[0]
    assert _verdict(d.run_round(inputs[20])) == verdicts[20]
    calls = fork.protocol.verifier.calls
    assert _verdict(fork.run_round(inputs[20])) == verdicts[20]
    assert fork.protocol.verifier.calls == calls  # every signature was checked by the original
    # a twin whose round differs by one participant verifies only what that one changed
    twin = d.fork()
    deep = copy.deepcopy(twin)
    changed = RoundInput(
        inputs[21].round, inputs[21].time, _without(inputs[21].reports, "cav_2"), inputs[21].faults
    )
    assert _verdict(d.run_round(inputs[21])) == verdicts[21]
    calls = twin.protocol.verifier.calls
    assert _verdict(twin.run_round(changed)) == _verdict(deep.run_round(changed))
    assert twin.protocol.verifier.calls - calls < deep.protocol.verifier.calls - calls


def test_a_long_lived_protocol_keeps_no_past_episodes_cache_entries(small_bank):
    """The protocol's caches of pure functions are keyed by the episode's keys: each reset
    starts them empty, so an environment reset for thousands of training episodes does not
    grow by every past episode's entries (about 60 KB an episode before)."""
    env = conclave_env.parallel_env(bank=small_bank, defense="conclave", max_rounds=2)

    def sizes() -> tuple:
        p = env.unwrapped.defense.protocol
        caches = [p.link_keys._macs, p.link_keys._cache, p.verifier._keys, p.verifier._results]
        caches += [getattr(p.checker, n) for n in type(p.checker)._SHALLOW]
        return tuple(len(c) for c in caches)

    seen = []
    for ep in range(4):
        env.reset(seed=ep)
        while env.agents:
            env.step({})
        seen.append(sizes())
    env.close()
    assert all(n > 0 for n in seen[0][:3])
    assert seen[1:] == seen[:1] * 3


def test_a_fork_copies_the_protocols_token_dicts_flat_and_owns_them(recorded):
    """``ConclaveProtocol.flat_copies``: dicts and sets of immutable tokens, keys and names are
    copied flat by a fork, so the fork owns them (writing to one leaves the other unchanged);
    a dict holding anything mutable is deep-copied as before."""
    start, inputs, _ = recorded["conclave"]
    d = copy.deepcopy(start)
    for ri in inputs[:6]:
        d.run_round(ri)
    p = d.protocol
    flat = {id(c) for c, _ in p.flat_copies()}
    assert all(id(t) in flat for t in p.peer_tokens.values())
    assert id(p.rsu._nonces) in flat and id(p.revoked) in flat
    assert id(p.rsu._expected_memo) not in flat  # a shared cache stays shared
    name = next(iter(p.members))
    hostile = {"x": [1, 2]}  # not immutable: left to the deep copy
    p.members[name].archive[99] = hostile
    fork = d.fork()
    fp = fork.protocol
    for q, toks in p.peer_tokens.items():
        assert fp.peer_tokens[q] == toks and fp.peer_tokens[q] is not toks
    assert fp.rsu._nonces == p.rsu._nonces and fp.rsu._nonces is not p.rsu._nonces
    assert fp.rsu.revoked is fp.revoked is not p.revoked  # one copy for both references
    assert fp.members[name].archive[99] == hostile
    assert fp.members[name].archive[99] is not hostile
    fp.peer_tokens[name].clear()
    fp.rsu._nonces.add(b"fork only")
    assert p.peer_tokens[name] and b"fork only" not in p.rsu._nonces
