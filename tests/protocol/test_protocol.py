"""ConclaveProtocol end to end: honest runs, determinism, and E10-E13 attribution."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from attacks.transmit import TRANSMIT_FAULTS, ByzantineDrop, Replay
from conclave_env.protocol import ChannelConfig, ProtocolOutcome, TransmitHooks, decode
from conclave_env.protocol.checks import REASONS
from conclave_env.stages import Fault, Stage
from tests.protocol.conftest import Scenario


@pytest.mark.slow
def test_thousand_honest_rounds_no_rejection():
    sc = Scenario(k=2)
    for r in range(1000):
        out = sc.step(r)
        assert not out.rejected, (r, out.rejected, out.evidence)
        assert not out.evidence, (r, out.evidence)
        assert set(out.agreed) == set(sc.names)
        assert out.one_step
    assert (out.n, out.t, out.weakly_one_step, out.strongly_one_step) == (6, 1, True, False)


def test_outcome_and_transcript():
    sc = Scenario(k=2)
    out = sc.step(0)
    assert isinstance(out, ProtocolOutcome)
    reps_sent = {s for r, s, q, d in out.transcript if d[3] == 1}
    assert reps_sent == set(sc.names)
    assert any(q == "rsu_0" and d[3] == 3 for r, s, q, d in out.transcript)  # votes to RSU
    for r, _s, _q, d in out.transcript:
        assert r == 0 and isinstance(d, bytes)
        decode(d)


def test_same_seed_same_transcript_bytes():
    def run(seed):
        sc = Scenario(seed=seed, k=2, channel_config=ChannelConfig(loss=0.1))
        return [
            sc.step(r, (ByzantineDrop("E12", ("cav_0",), 0.3, 2.0),)).transcript for r in range(35)
        ], sc.proto.setup_transcript

    assert run(5) == run(5)
    assert run(5)[1] != run(6)[1]


def _attack(fid, start=3.0, rounds=12, target=("cav_1",), **kw):
    fault = TRANSMIT_FAULTS[fid](fid, target, 0.2, start, **kw)
    sc = Scenario(k=2)
    first = {}
    for r in range(rounds):
        out = sc.step(r, (fault,))
        for name, reason in out.rejected.items():
            assert name in target, (fid, r, out.rejected, out.evidence)
            assert r >= start
            first.setdefault(name, (r, reason))
            assert name not in out.agreed
        others = set(sc.names) - set(target)
        assert others <= set(out.agreed), (fid, r, out.agreed.keys())
    return first


@pytest.mark.parametrize(
    "fid,reason,kw",
    [
        ("E10", "invalid-credential", {}),
        ("E11", "expired-token", {}),
        ("E12", "missing", {}),
        ("E13", "replay", {}),
        ("E13", "replay", {"mode": "own"}),
        ("E13", "replay", {"victim": "cis_1"}),
    ],
)
def test_transmit_faults_reject_target_only(fid, reason, kw):
    first = _attack(fid, **kw)
    assert set(first) == {"cav_1"}
    r, why = first["cav_1"]
    assert r <= 3 + 1 and why == reason


def test_several_targets_and_faults():
    faults = (TRANSMIT_FAULTS["E12"]("E12", ("cav_0", "cis_1"), 0.5, 2.0),)
    sc = Scenario(k=2, cavs=6, cises=2, t="max")  # n = 8, t = 2: two droppers within the bound
    for r in range(6):
        out = sc.step(r, faults)
        if r == 2:
            assert out.rejected == {"cav_0": "missing", "cis_1": "missing"}
        elif r > 2:  # revoked for the rest of the epoch (the default policy)
            assert out.rejected == {"cav_0": "revoked", "cis_1": "revoked"}
        else:
            assert not out.rejected


def test_replay_victim_and_drop_victim_not_blamed():
    f = Replay("E13", ("cav_3",), 0.0, 1.0, victim="cav_0")
    sc = Scenario(k=2)
    for r in range(4):
        out = sc.step(r, (f,))
        assert "cav_0" not in out.rejected
        if r >= 2:
            assert set(out.rejected) == {"cav_3"}
            assert out.rejected["cav_3"] in ("replay", "revoked")
            assert "cav_0" in out.agreed


def test_drop_forces_real_agreement_and_views_agree():
    f = ByzantineDrop("E12", ("cav_2",), 0.4, 0.0)
    sc = Scenario(k=2)
    out = sc.step(0, (f,))
    assert not out.one_step and "cav_2" in out.ba_senders
    assert any(d[3] == 5 for *_, d in out.transcript)  # phase-king frames on the wire
    assert out.rejected == {"cav_2": "missing"}
    assert_honest_views_agree(sc, out)


@dataclass
class Garbage(Fault, TransmitHooks):
    stage = Stage.TRANSMIT

    def tamper_outgoing(self, sender, receiver, packet, history):
        return packet[:20] + b"\xff" * 10 if packet[3] == 1 else packet


def test_malformed_packets_blamed_on_sender():
    sc = Scenario(k=2)
    out = sc.step(0, (Garbage("X", ("cis_0",), 0.0, 0.0),))
    assert out.rejected == {"cis_0": "malformed"}


def test_lossy_channel_never_blames_honest():
    sc = Scenario(k=2, channel_config=ChannelConfig(loss=0.2, jitter_s=0.01))
    for r in range(40):
        out = sc.step(r)
        assert not out.rejected
        assert len(out.agreed) >= 1


def test_reasons_vocabulary():
    assert set(REASONS) == {
        "invalid-credential",
        "expired-token",
        "replay",
        "equivocation",
        "missing",
        "malformed",
        "invalid-report",
        "forged-value",
        "deviation",
        "false-decision",
        "unkeyed-frame",
        "revoked",
    }


@dataclass
class Equivocate(Fault, TransmitHooks):
    stage = Stage.TRANSMIT

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] != 1 or receiver != history.peers[-1]:
            return packet
        msg = decode(packet)
        rep = msg.report
        from dataclasses import replace

        return history.reseal(replace(msg, report=replace(rep, speed=rep.speed + 1.0)))


def test_equivocation_detected():
    sc = Scenario(k=2)
    out = sc.step(0, (Equivocate("X", ("cav_1",), 0.0, 0.0),))
    assert out.rejected == {"cav_1": "equivocation"}
    assert_honest_views_agree(sc, out)


def assert_honest_views_agree(sc, out) -> None:
    """Every participant not rejected ends with the very same view, slot by slot, and the
    outcome says so (this fails if any one of them differs)."""
    honest = [q for q in sc.names if q not in out.rejected]
    assert set(out.views) == set(sc.names)
    first = out.views[honest[0]]
    assert len(first) == len(sc.names)
    for q in honest:
        assert out.views[q] == first, (q, out.views[q], first)
    assert out.status == "agreed" and not out.disputed
    for j, a in enumerate(sc.names):
        assert (a in out.agreed) == (first[j] is not None and a not in out.rejected)
