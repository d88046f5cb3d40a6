"""Deep copies (and pickles) of the protocol continue exactly like the original, independently.

Campaigns share a fault-free warm-up between tests by ``copy.deepcopy`` of the environment;
the copy must then produce the same outcomes and transcript bytes as the original would,
across token renewals and transmit faults set after the copy, without the two sharing state.
"""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest

import attacks
import conclave_env
from conclave_env.protocol.wire import report_digest
from tests.protocol.conftest import Scenario, make_reports

FAULTS = (None, "E10", "E11", "E12", "E13")


def _outcome(out) -> tuple:
    """Everything a round's ProtocolOutcome says, in comparable form (reports by digest)."""
    return (
        {n: report_digest(r) for n, r in out.agreed.items()},
        out.rejected,
        out.evidence,
        list(out.transcript),
        out.one_step,
        out.n,
        out.t,
        out.weakly_one_step,
        out.strongly_one_step,
        out.ba_senders,
    )


def _run(proto, rounds: list[tuple[int, dict]], faults: tuple) -> list[tuple]:
    return [_outcome(proto.run_round(r, float(r), reps, faults)) for r, reps in rounds]


@pytest.fixture(scope="module")
def warmed():
    """A protocol 20 rounds in (tokens renew at 27 s), and the reports of rounds 20-59."""
    sc = Scenario(k=2)
    for r in range(20):
        sc.step(r)
    data = np.random.default_rng(7)
    return sc.proto, [(r, make_reports(sc.names, r, data, 2)) for r in range(20, 60)]


@pytest.mark.parametrize("fid", FAULTS)
def test_protocol_copy_continues_identically_and_independently(warmed, fid):
    base, rounds = warmed
    proto, twin, first = copy.deepcopy(base), copy.deepcopy(base), copy.deepcopy(base)

    def faults():  # a fresh fault object per protocol
        return () if fid is None else (attacks.make(fid, ["cav_1"], 1.0, 22.0),)

    # one copy stepped on its own first: no copy (nor the original) may move another
    ref = _run(first, rounds, faults())
    fa, fb = faults(), faults()
    got_a, got_b = [], []
    for r, reps in rounds:  # interleaved: any shared state (rng, caches) would show
        got_a += _run(proto, [(r, reps)], fa)
        got_b += _run(twin, [(r, reps)], fb)
    assert got_a == ref and got_b == ref
    assert proto.setup_transcript == first.setup_transcript == base.setup_transcript
    assert proto.last_transcript == twin.last_transcript == first.last_transcript
    if fid is None:
        assert not any(o[1] for o in ref)
        renewals = [o for o in ref if any(d[3] == 6 for *_, d in o[3])]  # RenewalRequest
        assert renewals, "no token renewal after the copy"
    else:
        assert any("cav_1" in o[1] for o in ref), fid
    # the original was not advanced by any of it
    assert base.members["cav_0"].token.issued_at < 20.0


def test_copy_holds_its_own_keys_and_state(warmed):
    base, _ = warmed
    c = copy.deepcopy(base)
    assert c.rng is not base.rng and c.rsu.verifier is c.verifier is not base.verifier
    assert c.minter._mnf is c.mnf and c.rsu.kx_key is not base.rsu.kx_key
    assert c.rsu.kx_pub == base.rsu.kx_pub
    for n, m in base.members.items():
        cm = c.members[n]
        assert cm.sign_key is not m.sign_key and cm.sign_pub == m.sign_pub
        assert cm.kx_key.public_key().public_bytes_raw() == m.kx_key.public_key().public_bytes_raw()
    assert set(c.rsu.round_keys) == set(base.rsu.round_keys)
    for e, k in base.rsu.round_keys.items():
        assert (
            c.rsu.round_keys[e].public_key().public_bytes_raw() == k.public_key().public_bytes_raw()
        )
    for orig, cp in (
        (base.verifier, c.verifier),
        (base.checker, c.checker),
        (base.link_keys, c.link_keys),
    ):
        for name in type(orig)._SHALLOW:  # caches copied as plain dicts: equal, not shared
            assert getattr(cp, name) == getattr(orig, name)
            assert getattr(cp, name) is not getattr(orig, name)
    assert c.checker.verifier is c.verifier
    assert base.verifier._results and base.checker._results
    macs = base.link_keys._macs
    assert macs, "the warm-up derived no link MACs"
    for ck, mac in macs.items():
        cmac = c.link_keys._macs[ck]
        assert (mac is None) == (cmac is None)
        if mac is not None:
            assert cmac is not mac and cmac.state is not mac.state
            assert cmac.tag(b"frame") == mac.tag(b"frame")


def test_pickle_round_trip_continues_identically(warmed):
    base, rounds = warmed
    a, b = copy.deepcopy(base), pickle.loads(pickle.dumps(base))
    faults = (attacks.make("E13", ["cav_1"], 1.0, 25.0),)
    assert _run(b, rounds[:12], faults) == _run(a, rounds[:12], faults)


# --- the whole environment ------------------------------------------------------------------


def _same(x, y) -> bool:
    if isinstance(x, dict):
        return isinstance(y, dict) and x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x)
    if isinstance(x, list | tuple):
        return type(x) is type(y) and len(x) == len(y) and all(map(_same, x, y))
    if isinstance(x, np.ndarray):
        return np.array_equal(x, y, equal_nan=True)
    if isinstance(x, float) and math.isnan(x):
        return isinstance(y, float) and math.isnan(y)
    return type(x) is type(y) and x == y


@pytest.fixture(scope="module")
def bank(short_bank):
    return short_bank(80.0)


def _steps(env, zeros, faults, rounds) -> list:
    if faults is not None:
        env.set_faults(faults)
    out = []
    for _ in range(rounds):
        obs, rew, term, trunc, infos = env.step(zeros)
        out.append((obs, rew, term, trunc, infos, env.transcript()))
    return out


@pytest.mark.parametrize(
    "fid", [f if f in (None, "E11") else pytest.param(f, marks=pytest.mark.slow) for f in FAULTS]
)
def test_env_copy_continues_identically(bank, fid):
    env = conclave_env.parallel_env(info_level="full", defense="conclave", bank=bank, max_rounds=70)
    env.reset(seed=0)
    zeros = {a: np.zeros(10, np.float32) for a in env.agents}
    for _ in range(35):
        env.step(zeros)
    first, second = copy.deepcopy(env), copy.deepcopy(env)

    def faults():  # a fresh fault object per env, set after the copy
        return None if fid is None else [attacks.make(fid, ["cav_1"], 1.0, 37.0)]

    ref = _steps(first, zeros, faults(), 35)  # through the renewal at 54 s and to the end
    a, b = _steps(env, zeros, faults(), 35), _steps(second, zeros, faults(), 35)
    assert _same(a, ref) and _same(b, ref)
    assert not env.agents and not second.agents
    statuses = {i["status"] for *_, infos, _tx in ref for i in infos.values()}
    renewed = any(any(d[3] == 6 for *_, d in tx) for *_, tx in ref)
    assert renewed
    if fid is None:
        assert "rejected" not in statuses
    else:
        assert any(infos["cav_1"]["status"] == "rejected" for *_, infos, _tx in ref), fid


def test_immutable_credentials_and_tokens_are_shared_by_copies(warmed):
    """Tokens, credentials and epoch keys (frozen, every field immutable) are their own deep
    copy; one holding a mutable field (as a hostile participant might build) is copied."""
    from dataclasses import replace

    from conclave_env.protocol.wire import EpochKey, RoundToken

    proto = warmed[0]
    member = next(iter(proto.members.values()))
    token, cred = member.token, member.credential
    assert isinstance(token, RoundToken)
    twin = copy.deepcopy(proto)
    copied = twin.members[member.name]
    assert copied is not member and copied.token is token and copied.credential is cred
    key = EpochKey(1, bytes(16), bytes(32), bytes(64), bytes(64))
    assert copy.deepcopy(key) is key
    odd = replace(token, signature=bytearray(token.signature))
    dup = copy.deepcopy(odd)
    assert dup is not odd and dup == odd and dup.signature is not odd.signature
    nested = replace(cred, public=replace(cred.public, chal=bytearray(cred.public.chal)))
    dup = copy.deepcopy(nested)
    assert dup is not nested and dup.public.chal == nested.public.chal
    assert dup.public.chal is not nested.public.chal


def test_signing_is_memoized_per_key_and_gives_the_keys_own_signature():
    """``sign`` makes each distinct (key, domain, digest) signature once (Ed25519 is
    deterministic): the bytes are the key's own, and another key never gets them."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    from conclave_env.protocol.crypto import sign

    a, b = Ed25519PrivateKey.generate(), Ed25519PrivateKey.generate()
    digest = bytes(range(32))
    sa = sign(a, b"sensing", digest)
    assert sa == a.sign(b"conclave/v1/sig/sensing/" + digest)
    assert sign(a, b"sensing", digest) is sa  # served from the memo
    assert sign(b, b"sensing", digest) == b.sign(b"conclave/v1/sig/sensing/" + digest) != sa
    assert sign(a, b"token", digest) != sa
    a.public_key().verify(sa, b"conclave/v1/sig/sensing/" + digest)


def test_token_digest_cache_tells_negative_zero_from_zero():
    """Tokens equal as values but encoded differently (issued_at 0.0 and -0.0) get their own
    digests: a cached digest of one never vouches for the other's signature."""
    from dataclasses import replace

    from conclave_env.protocol.checks import SensingChecker
    from conclave_env.protocol.crypto import Verifier
    from conclave_env.protocol.rsu import token_digest
    from conclave_env.protocol.sensing import _ZERO_TOKEN

    c = SensingChecker(Verifier())
    t0 = replace(_ZERO_TOKEN, issued_at=0.0)
    t1 = replace(_ZERO_TOKEN, issued_at=-0.0)
    assert c.token_digest(t0) == token_digest(t0)
    assert c.token_digest(t1) == token_digest(t1) != token_digest(t0)
