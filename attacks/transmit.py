"""Transmit-stage faults E10-E13 (paper Table 1), acting through the protocol's TransmitHooks.

Each one changes only what its target puts on the wire; the protocol must reject the target
because a verification fails or the witness sees the misbehaviour, never because of a flag.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

from conclave_env.protocol.credentials import Credential, Minter
from conclave_env.protocol.hooks import PacketHistory, TransmitHooks
from conclave_env.protocol.wire import ProtocolError, RoundToken, SensingMessage
from conclave_env.stages import FAULTS, Fault, Stage


@dataclass
class TransmitFault(Fault, TransmitHooks):
    """A communication fault of the paper: its catalogue severity is how many participants."""

    stage = Stage.TRANSMIT
    fault_class: ClassVar[str] = "communication"
    unit: ClassVar[str] = "participants"
    severity_range: ClassVar[tuple[float, float]] = (1.0, 16.0)
    steps: ClassVar[tuple[float, ...]] = (1.0, 2.0, 3.0, 4.0)
    severity_is_count: ClassVar[bool] = True


@dataclass
class UnauthorizedUser(TransmitFault, fault_id="E10"):
    """E10: the target's credential was minted without the Government (only S_m took part)."""

    name: ClassVar[str] = "unauthorized user (invalid authentication challenge)"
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
class ExpiredToken(TransmitFault, fault_id="E11"):
    """E11: the target presents a round token older than the accepted window (two epochs+)."""

    name: ClassVar[str] = "expired round token"

    def tamper_token(
        self, agent: str, token: RoundToken, archive: Mapping[int, RoundToken]
    ) -> RoundToken:
        old = [e for e in archive if e <= token.epoch - 2]
        if old:
            return archive[max(old)]
        return archive[min(archive)] if archive else token


@dataclass
class ByzantineDrop(TransmitFault, fault_id="E12"):
    """E12: the target drops its packets to a fraction ``severity`` of its peers (at least one)."""

    name: ClassVar[str] = "Byzantine fault (drops its packets to peers)"

    @classmethod
    def severity_argument(cls, severity: float, options: dict[str, Any]) -> float:
        """The catalogue's severity is the paper's N (how many drop); this fault's own severity is
        the fraction of peers each of them drops, ``drop_fraction`` (default 0.5)."""
        return options.pop("drop_fraction", 0.5)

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
class Replay(TransmitFault, fault_id="E13"):
    """E13: the target re-sends a peer's sensing message of the previous round instead of its own.

    ``mode="other"``: the peer's frame verbatim (under the peer's identity); ``mode="own"``:
    the peer's old report re-wrapped and signed under the target's own identity.
    """

    name: ClassVar[str] = "replay of a peer's previous-round data"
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


#: this module's registered faults by id (derived from the registrations, not a second list)
TRANSMIT_FAULTS: dict[str, type[Fault]] = {
    fid: cls for fid, cls in FAULTS.items() if cls.__module__ == __name__
}
