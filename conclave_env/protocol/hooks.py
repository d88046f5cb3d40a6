"""What a transmit-stage fault may do: the hooks the protocol calls on active TRANSMIT faults.

Faults (attacks/transmit.py) subclass ``conclave_env.stages.Fault`` and ``TransmitHooks`` and
override the hooks they need. The protocol calls them only for the fault's active targets;
every default is the identity. A hook never sees another participant's secrets: it gets the
target's own material, a ``Minter`` (which forges with impostor stakeholders), the target's own
token archive, and the previous round's wire log.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from conclave_env.protocol.credentials import Credential, Minter
from conclave_env.protocol.wire import Message, RoundToken, decode


@dataclass(frozen=True)
class PacketHistory:
    """What an outgoing-packet hook may use."""

    round: int
    time: float
    # last round's transcript: a sequence of (round, sender, receiver, bytes) (a WireLog)
    previous: Sequence[tuple[int, str, str, bytes]]
    peers: tuple[str, ...]  # the round's participants, sorted
    # re-sign a SensingMessage with the sender's own key (None: no frame can carry it)
    reseal: Callable[[Message], bytes | None]
    # re-encode an echo, vote or BA frame to ``msg.receiver`` under the sender's own link key
    # (a Byzantine participant holds its keys: it can MAC whatever it likes); None when no
    # frame can carry the message
    relink: Callable[[Message], bytes | None] | None = None

    @staticmethod
    def decode(data: bytes) -> Message:
        return decode(data)


class TransmitHooks:
    """Mixin of transmit-stage hooks; the defaults leave everything unchanged."""

    def tamper_credential(self, agent: str, credential: Credential, minter: Minter) -> Credential:
        """The credential ``agent`` presents this round (E10 swaps in a forged one)."""
        return credential

    def tamper_token(
        self, agent: str, token: RoundToken, archive: Mapping[int, RoundToken]
    ) -> RoundToken:
        """The round token ``agent`` presents (E11 picks an old one from its archive)."""
        return token

    def tamper_outgoing(
        self, sender: str, receiver: str, packet: bytes, history: PacketHistory
    ) -> bytes | None:
        """The packet actually put on the sender->receiver link; None drops it (E12, E13)."""
        return packet
