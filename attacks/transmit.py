"""Transmit-stage faults E10-E13 (paper Table 1), acting through the protocol's TransmitHooks.

Each one changes only what its target puts on the wire; the protocol must reject the target
because a verification fails or the witness sees the misbehaviour, never because of a flag.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from conclave_env.protocol.credentials import Credential, Minter
from conclave_env.protocol.hooks import PacketHistory, TransmitHooks
from conclave_env.protocol.messages import RoundToken, SensingMessage
from conclave_env.protocol.wire import ProtocolError
from conclave_env.stages import Fault, Stage


@dataclass
class UnauthorizedUser(Fault, TransmitHooks):
    """E10: the target's credential was minted without the Government (only S_m took part)."""

    stage = Stage.TRANSMIT
    with_mnf: bool = True
    with_gov: bool = False
    _forged: dict[str, Credential] = field(default_factory=dict, repr=False)

    def tamper_credential(self, agent: str, credential: Credential, minter: Minter) -> Credential:
        if agent not in self._forged:
            self._forged[agent] = minter.mint(
                credential.public, with_mnf=self.with_mnf, with_gov=self.with_gov
            )
        return self._forged[agent]


@dataclass
class ExpiredToken(Fault, TransmitHooks):
    """E11: the target presents a round token older than the accepted window (two epochs+)."""

    stage = Stage.TRANSMIT

    def tamper_token(
        self, agent: str, token: RoundToken, archive: Mapping[int, RoundToken]
    ) -> RoundToken:
        old = [e for e in archive if e <= token.epoch - 2]
        if old:
            return archive[max(old)]
        return archive[min(archive)] if archive else token


@dataclass
class ByzantineDrop(Fault, TransmitHooks):
    """E12: the target drops its packets to a fraction ``severity`` of its peers (at least one)."""

    stage = Stage.TRANSMIT

    def dropped(self, sender: str, peers: tuple[str, ...]) -> set[str]:
        others = [p for p in peers if p != sender]
        k = min(len(others), max(1, math.ceil(self.severity * len(others))))
        return set(others[:k])

    def tamper_outgoing(
        self, sender: str, receiver: str, packet: bytes, history: PacketHistory
    ) -> bytes | None:
        return None if receiver in self.dropped(sender, history.peers) else packet

    def tamper_unauthenticated(self, report, previous, round):
        """No consensus to notice: the fusion centre is among the peers the packet never reaches."""
        return None


@dataclass
class Replay(Fault, TransmitHooks):
    """E13: the target re-sends a peer's sensing message of the previous round instead of its own.

    ``mode="other"``: the peer's frame verbatim (under the peer's identity); ``mode="own"``:
    the peer's old report re-wrapped and signed under the target's own identity.
    """

    stage = Stage.TRANSMIT
    victim: str | None = None
    mode: str = "other"

    def tamper_outgoing(
        self, sender: str, receiver: str, packet: bytes, history: PacketHistory
    ) -> bytes | None:
        try:
            own = history.decode(packet)
        except ProtocolError:
            return packet
        if not isinstance(own, SensingMessage):
            return packet
        old = self._victim_packet(sender, receiver, history)
        if old is None:
            return packet
        if self.mode == "other":
            return old
        theirs = history.decode(old)
        assert isinstance(theirs, SensingMessage)
        return history.reseal(replace(own, report=theirs.report))

    def tamper_unauthenticated(self, report, previous, round):
        """Nothing authenticates the data: the peer's old report is taken as the target's own."""
        victims = [n for n in sorted(previous) if n != report.sender and n == (self.victim or n)]
        if not victims:
            return report
        old = previous[victims[0]]
        return replace(old, sender=report.sender, round=report.round, time=report.time)

    def _victim_packet(self, sender: str, receiver: str, history: PacketHistory) -> bytes | None:
        for rnd, src, dst, pkt in history.previous:
            if rnd != history.round - 1 or src == sender or (self.victim and src != self.victim):
                continue
            try:
                msg = history.decode(pkt)
            except ProtocolError:
                continue
            if isinstance(msg, SensingMessage) and msg.sender == src and dst in (receiver, sender):
                return pkt
        return None


TRANSMIT_FAULTS: dict[str, type[Fault]] = {
    "E10": UnauthorizedUser,
    "E11": ExpiredToken,
    "E12": ByzantineDrop,
    "E13": Replay,
}
