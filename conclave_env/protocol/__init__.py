"""CONClave's protocol layer: three-party authentication, channel, consensus.

Public entry points: ``ConclaveProtocol`` and ``ProtocolOutcome`` (one authentication +
consensus round), ``ChannelConfig`` (the simulated network), ``TransmitHooks`` (what transmit
faults may do), and from the wire format ``encode``/``decode`` and ``ProtocolError``; the
messages themselves and the rest of the codec are in ``conclave_env.protocol.wire``.
"""

from conclave_env.protocol.bosco import (
    T_POLICIES,
    BoscoConfig,
    bosco_step,
    default_t,
    max_t,
    one_step_t,
)
from conclave_env.protocol.channel import Channel, ChannelConfig
from conclave_env.protocol.checks import REASONS
from conclave_env.protocol.credentials import Credential, Minter, Stakeholder, enroll
from conclave_env.protocol.engine import ConclaveProtocol
from conclave_env.protocol.hooks import PacketHistory, TransmitHooks
from conclave_env.protocol.phase_king import phase_king
from conclave_env.protocol.round import ProtocolOutcome
from conclave_env.protocol.wire import ProtocolError, decode, encode

__all__ = [
    "REASONS",
    "T_POLICIES",
    "BoscoConfig",
    "Channel",
    "ChannelConfig",
    "ConclaveProtocol",
    "Credential",
    "Minter",
    "PacketHistory",
    "ProtocolError",
    "ProtocolOutcome",
    "Stakeholder",
    "TransmitHooks",
    "bosco_step",
    "decode",
    "default_t",
    "encode",
    "enroll",
    "max_t",
    "one_step_t",
    "phase_king",
]
