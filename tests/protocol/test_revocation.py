"""Revocation: a provable offence keeps its author out for one epoch's length at least and
blocks its token renewal meanwhile; the policy is configurable."""

from __future__ import annotations

from dataclasses import dataclass, replace

import pytest

from conclave_env.errors import ConfigError
from conclave_env.protocol import ConclaveProtocol, TransmitHooks, decode
from conclave_env.stages import Fault, Stage
from tests.protocol.conftest import Scenario


@dataclass
class EquivocateOnce(Fault, TransmitHooks):
    """Equivocates in round 0 only, then behaves."""

    stage = Stage.TRANSMIT

    def active(self, agent, time):
        return agent in self.target and time < 0.5

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] != 1 or receiver != history.peers[-1]:
            return packet
        msg = decode(packet)
        return history.reseal(replace(msg, report=replace(msg.report, speed=msg.report.speed + 1)))


def renewals(sc, name):
    """(round, granted) of every renewal response to ``name`` in the last round's log."""
    return [decode(d).granted for r, s, q, d in sc.proto.last_transcript if d[3] == 7 and q == name]


@pytest.mark.parametrize("policy", ["epoch", "episode"])
def test_offender_stays_rejected_and_cannot_renew(policy):
    sc = Scenario(k=2, revocation=policy)
    f = EquivocateOnce("X", ("cav_1",), 0.0, 0.0)
    assert sc.step(0, (f,)).rejected == {"cav_1": "equivocation"}
    denied = []
    for r in range(1, 30):  # the epoch is 30 s long; renewal comes due at 27 s
        out = sc.step(r, (f,))
        assert out.rejected == {"cav_1": "revoked"}, (r, out.rejected)
        assert "cav_1" not in out.agreed and set(out.agreed) == set(sc.names) - {"cav_1"}
        denied += renewals(sc, "cav_1")
    assert denied and not any(denied)  # it asked, and the RSU refused every time
    out = sc.step(31, (f,))  # next epoch: "epoch" lets it renew, "episode" never does
    if policy == "epoch":
        assert not out.rejected
    else:
        assert out.rejected == {"cav_1": "revoked"}


def test_no_revocation_policy_accepts_again():
    sc = Scenario(k=2, revocation="none")
    f = EquivocateOnce("X", ("cav_1",), 0.0, 0.0)
    assert sc.step(0, (f,)).rejected == {"cav_1": "equivocation"}
    assert not sc.step(1, (f,)).rejected


def test_revocation_policy_is_checked():
    with pytest.raises(ConfigError) as exc:
        ConclaveProtocol(revocation="forever")
    assert exc.value.field == "revocation"


def test_lossy_links_never_revoke_the_honest():
    from conclave_env.protocol import ChannelConfig

    sc = Scenario(k=2, channel_config=ChannelConfig(loss=0.2, jitter_s=0.01))
    for r in range(30):
        assert not sc.step(r).rejected


@dataclass
class EquivocateAtEpochEnd(EquivocateOnce):
    """Equivocates only in the last round of each 30 s epoch (29 s, 59 s, ...)."""

    def active(self, agent, time):
        return agent in self.target and time % 30.0 == 29.0


def test_an_offence_in_an_epochs_last_round_costs_a_whole_epoch():
    sc = Scenario(k=2)
    f = EquivocateAtEpochEnd("X", ("cav_1",), 0.0, 0.0)
    seen = {}
    for r in range(25, 62):
        seen[r] = sc.step(r, (f,)).rejected.get("cav_1")
    assert all(seen[r] is None for r in range(25, 29))
    assert seen[29] == "equivocation" and seen[59] == "equivocation"
    # out for one epoch's length from the offence, across the epoch boundary at 30 s
    assert all(seen[r] == "revoked" for r in range(30, 59)), seen
    assert all(seen[r] == "revoked" for r in range(60, 62)), seen
