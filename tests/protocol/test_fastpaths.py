"""The fast paths agree exactly with the reference ones they replace."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from attacks.transmit import ByzantineDrop, ExpiredToken, Replay, UnauthorizedUser
from conclave_env.protocol import BoscoConfig, ProtocolError, bosco_step, decode, encode
from conclave_env.protocol.bosco import bosco_steps
from conclave_env.protocol.channel import ChannelConfig
from conclave_env.protocol.crypto import LinkMac, mac
from conclave_env.protocol.hooks import TransmitHooks
from conclave_env.protocol.wire import CachedDecoder
from conclave_env.stages import Fault, Stage
from tests.protocol.conftest import Scenario
from tests.protocol.test_byzantine import LinkForger, king_forges, undecided

_SC = Scenario(seed=7)
for _r in range(2):
    _SC.step(_r)
_LINKS = [d for *_, d in _SC.proto.last_transcript if d[3] in (2, 3)]


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 12), st.integers(0, 6), st.integers(0, 2), st.integers(0, 1 << 30))
def test_bosco_steps_equals_bosco_step_per_process(n, s, extra, seed):
    cfg = BoscoConfig.make(n)
    rng = np.random.default_rng(seed)
    q = max(1, n - extra)
    votes = rng.integers(0, 1 + extra + 2, size=(q, cfg.quorum, s))
    own = rng.integers(0, 4, size=(q, s))
    val, dec = bosco_steps(votes, own, cfg)
    for i in range(q):
        v, d = bosco_step(votes[i], own[i], cfg)
        assert np.array_equal(val[i], v) and np.array_equal(dec[i], d)


def test_link_mac_equals_mac():
    for size in (0, 1, 127, 128, 129, 3000):
        key, data = os.urandom(32), os.urandom(size)
        m = LinkMac(key)
        assert m.tag(data) == mac(key, data)
        assert m.ok(data, mac(key, data)) and not m.ok(data + b"x", mac(key, data))


def _same(data: bytes) -> None:
    try:
        want = encode(decode(data))
    except ProtocolError:
        want = None
    dec = CachedDecoder()
    for _ in range(2):  # cold, then from the cache of common parts
        got = dec.lookup(data)
        assert (want is None) == isinstance(got, ProtocolError)
        if want is not None:
            assert encode(got) == want == data


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(range(len(_LINKS))),
    st.integers(0, 1 << 20),
    st.integers(0, 255),
    st.sampled_from("sdi"),
)
def test_cached_link_decode_matches_decode_on_mutations(i, pos, val, op):
    b = bytearray(_LINKS[i])
    p = pos % len(b)
    if op == "s":
        b[p] = val
    elif op == "d":
        del b[p : p + 1 + val % 8]
    else:
        b[p:p] = bytes([val]) * (1 + val % 4)
    _same(bytes(b))
    _same(_LINKS[i])


def test_transcript_deterministic_across_protocol_instances():
    a, b = Scenario(seed=9), Scenario(seed=9)
    for r in range(4):
        assert a.step(r).transcript == b.step(r).transcript


@dataclass
class _CopyPackets(Fault, TransmitHooks):
    """Puts an equal copy of every packet on the air (same bytes, another object): the round
    then checks every frame on its reference path (decode + tag) instead of the shortcuts for
    frames sent exactly as built."""

    stage = Stage.TRANSMIT

    def tamper_outgoing(self, sender, receiver, packet, history):
        return bytes(bytearray(packet))


def _outcomes(faults, rounds: int = 5, **kw):
    sc = Scenario(seed=11, **kw)
    out = []
    for r in range(rounds):
        o = sc.step(r, faults(sc.names))
        out.append(
            (
                o.transcript,
                o.rejected,
                o.evidence,
                sorted(o.agreed),
                o.ba_senders,
                [o.agreed[a].tracks.position.tobytes() for a in sorted(o.agreed)],
            )
        )
    return out


@pytest.mark.parametrize(
    "faults",
    [
        lambda names: (),
        lambda names: (ByzantineDrop("E12", ("cav_0",), 0.5, 1.0),),
        lambda names: (UnauthorizedUser("E10", ("cis_0",), 0.0, 0.0),),
        lambda names: (ExpiredToken("E11", ("cav_1",), 0.0, 0.0),),
        lambda names: (Replay("E13", ("cav_3",), 0.0, 1.0, victim="cav_0"),),
    ],
)
@pytest.mark.parametrize("kw", [{}, {"channel_config": ChannelConfig(loss=0.2, jitter_s=0.03)}])
def test_shortcuts_for_unmodified_frames_match_reference_checks(faults, kw):
    """Frames sent exactly as built skip the per-frame parse and the receiver's tag recompute
    (the witness's verdict and the sender's MAC stand for them); same outcome either way."""
    fast = _outcomes(faults, **kw)
    slow = _outcomes(lambda names: (*faults(names), _CopyPackets("copy", tuple(names), 0, 0)), **kw)
    assert fast == slow


@pytest.mark.parametrize(
    "faults",
    [
        lambda names: (LinkForger("undecided", ("cav_0",), 0, 0, rewrite=undecided),),
        lambda names: (LinkForger("king", ("cav_0",), 0, 0, rewrite=king_forges("fabricated")),),
        lambda names: (LinkForger("king", ("cav_0",), 0, 0, rewrite=king_forges("other")),),
    ],
)
@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"channel_config": ChannelConfig(loss=0.1, jitter_s=0.03)},
        {"cavs": 8, "cises": 4, "t": "max"},  # t = 3: phase king every round, four phases
    ],
)
def test_phase_king_shortcuts_for_unhooked_senders_match_reference_checks(faults, kw):
    """Phase king forced every round (a Byzantine participant votes undecided, and as king
    forges values): the BA steps of senders without transmit faults take the one-pass path,
    the same outcome as every frame checked on the reference path."""
    fast = _outcomes(faults, rounds=3, **kw)
    assert any(o[4] for o in fast)  # phase king ran
    slow = _outcomes(
        lambda names: (*faults(names), _CopyPackets("copy", tuple(names), 0, 0)), rounds=3, **kw
    )
    assert fast == slow


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 7), st.integers(0, 5), st.integers(0, 3), st.integers(0, 1 << 30))
def test_phase_king_counts_equal_a_direct_count(n, s, extra, seed):
    """counts[q, s, v]: how many processes told q the value v for sender s; anything negative
    (no value, or a Byzantine garbage id) counts nowhere."""
    from conclave_env.protocol.phase_king import _counts

    rng = np.random.default_rng(seed)
    received = rng.integers(-3, 6, size=(n, n, s))
    k = int(max(received.max(initial=0), 0)) + 1 + extra
    got = _counts(received, k)
    want = np.zeros((n, s, k), np.int64)
    for q in range(n):
        for p in range(n):
            for j in range(s):
                if received[q, p, j] >= 0:
                    want[q, j, received[q, p, j]] += 1
    assert got.shape == want.shape and np.array_equal(got, want)
