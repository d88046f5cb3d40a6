"""The RSU blames omissions it can prove from what it saw delivered: an echo that says
"nothing" for a sensing message its sender received, and an "undecided" vote where the echoes
its sender received decide. Never an honest participant, with loss or without."""

from __future__ import annotations

from dataclasses import dataclass, replace

import pytest

from conclave_env.protocol import ChannelConfig, TransmitHooks, decode
from conclave_env.protocol.wire import EchoMessage
from conclave_env.stages import Fault, Stage
from tests.protocol.adversary import Insider
from tests.protocol.conftest import Scenario


@dataclass
class SaysNothing(Fault, TransmitHooks):
    """Echoes "nothing" for the slots in ``slots`` (all of them if empty), re-MAC'd."""

    stage = Stage.TRANSMIT
    slots: tuple[str, ...] = ()

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] != 2:
            return packet
        msg = decode(packet)
        assert isinstance(msg, EchoMessage)
        entries = tuple(
            (s, None if not self.slots or s in self.slots else v) for s, v in msg.entries
        )
        return history.relink(replace(msg, entries=entries))


def _notes(out, name: str) -> str:
    return " ".join(out.evidence.get(name, []))


@pytest.mark.parametrize("slots", [(), ("cis_0",)], ids=["every-slot", "one-peer"])
def test_an_echo_omitting_a_received_sensing_message_is_rejected(slots):
    sc = Scenario(k=2)
    bad = "cav_2"
    f = SaysNothing("O", (bad,), 0.0, 0.0, slots=slots)
    out = sc.step(0, (f,))
    assert out.rejected == {bad: "deviation"}, out.evidence
    assert "whose sensing message it received" in _notes(out, bad)
    assert out.status == "agreed"
    assert all(s in out.agreed for s in sc.names if s != bad)


def test_an_echo_omitting_a_late_sensing_message_is_not_blamed():
    """The slot's sensing message reached the echoer after the deadline: "nothing" is due."""
    late = ChannelConfig(links={("cis_0", "cav_2"): (0.2, 0.0)})
    sc = Scenario(k=2, channel_config=late)
    out = sc.step(0, (SaysNothing("O", ("cav_2",), 0.0, 0.0, slots=("cis_0",)),))
    assert "cav_2" not in out.rejected, out.evidence


def test_an_undecided_vote_where_the_echoes_decide_is_rejected():
    sc = Scenario(k=2)  # n = 6, t = 1: Bosco's one-step path
    bad = "cav_3"
    out = sc.step(0, (Insider("I", (bad,), 0.0, 0.0, strategies=("undecided",)),))
    assert out.rejected == {bad: "deviation"}, out.evidence
    assert "which the echoes it received decide" in _notes(out, bad)
    assert out.status == "agreed"


def test_an_undecided_vote_without_a_one_step_path_is_not_blamed():
    """n = 12 with t = 3 (n <= 5t): nobody decides in one step, so "undecided" is due."""
    sc = Scenario(cavs=8, cises=4, k=2, t="max")
    out = sc.step(0, (Insider("I", ("cav_3",), 0.0, 0.0, strategies=("undecided",)),))
    assert not out.rejected, out.evidence


@dataclass
class PassThrough(Fault, TransmitHooks):
    """Sends every frame as the honest code made it, through the hooked path: the RSU's
    omission checks then run on honest frames (they skip participants without hooks)."""

    stage = Stage.TRANSMIT

    def tamper_outgoing(self, sender, receiver, packet, history):
        return packet


@pytest.mark.parametrize("attempts", [8, 1], ids=["retransmission", "no-retransmission"])
def test_no_honest_participant_is_blamed_for_an_omission_under_loss(attempts):
    sc = Scenario(k=2, channel_config=ChannelConfig(loss=0.2, attempts=attempts))
    hooked = (PassThrough("P", tuple(sc.names), 0.0, 0.0),)
    for r in range(6):
        out = sc.step(r, hooked)
        assert not out.rejected, (r, out.evidence)
        assert not any(
            "whose sensing message" in n or "echoes it received decide" in n
            for notes in out.evidence.values()
            for n in notes
        )
