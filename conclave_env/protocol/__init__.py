"""CONClave's protocol layer: wire format, three-party authentication, channel, consensus.

Public entry points: ``encode``/``decode`` (the wire format), ``ProtocolError``,
``ConclaveProtocol`` and ``ProtocolOutcome`` (one authentication + consensus round),
``ChannelConfig`` (the simulated network), ``TransmitHooks`` (what transmit faults may do).
"""

from conclave_env.protocol.bosco import BoscoConfig, bosco_step, default_t
from conclave_env.protocol.channel import Channel, ChannelConfig
from conclave_env.protocol.checks import REASONS
from conclave_env.protocol.credentials import Credential, Minter, Stakeholder, enroll
from conclave_env.protocol.engine import ConclaveProtocol, ProtocolOutcome
from conclave_env.protocol.hooks import PacketHistory, TransmitHooks
from conclave_env.protocol.phase_king import phase_king
from conclave_env.protocol.wire import (
    BaMessage,
    BaStart,
    DistributionPayload,
    EchoMessage,
    EpochKey,
    Message,
    ProtocolError,
    PublicCredential,
    RenewalRequest,
    RenewalResponse,
    RoundDistribution,
    RoundToken,
    SensingMessage,
    TokenBundle,
    VoteMessage,
    decode,
    encode,
)

__all__ = [
    "REASONS",
    "BaMessage",
    "BaStart",
    "BoscoConfig",
    "Channel",
    "ChannelConfig",
    "ConclaveProtocol",
    "Credential",
    "DistributionPayload",
    "EchoMessage",
    "EpochKey",
    "Message",
    "Minter",
    "PacketHistory",
    "ProtocolError",
    "ProtocolOutcome",
    "PublicCredential",
    "RenewalRequest",
    "RenewalResponse",
    "RoundDistribution",
    "RoundToken",
    "SensingMessage",
    "Stakeholder",
    "TokenBundle",
    "TransmitHooks",
    "VoteMessage",
    "bosco_step",
    "decode",
    "default_t",
    "encode",
    "enroll",
    "phase_king",
]
