"""Every wire message of the protocol, and its exact binary form.

Frame: ``b"CV" | version u8 | type u8 | payload length u32 | body | trailer``. The trailer is an
Ed25519 signature (64 bytes) for signed messages, an HMAC tag (16 bytes) for link-authenticated
ones, or absent for inner payloads that travel only encrypted. ``encode``/``decode`` round-trip
exactly; ``decode`` raises ``ProtocolError`` and nothing else on malformed input.
"""

from conclave_env.protocol.codec import (
    decode,
    encode,
    frame_digest,
    report_digest,
    seal,
    trailer_len,
    unsigned_frame,
)
from conclave_env.protocol.linkframes import CachedDecoder, encode_link
from conclave_env.protocol.schema import (
    AEAD_NONCE,
    CHAL_BYTES,
    KEY,
    NONCE,
    SIG,
    TAG,
    UUID,
    BaMessage,
    BaStart,
    DistributionPayload,
    EchoMessage,
    EpochKey,
    Message,
    PublicCredential,
    RenewalRequest,
    RenewalResponse,
    RoundDistribution,
    RoundToken,
    SensingMessage,
    TokenBundle,
    Value,
    VoteMessage,
)

__all__ = [
    "AEAD_NONCE",
    "CHAL_BYTES",
    "KEY",
    "NONCE",
    "SIG",
    "TAG",
    "UUID",
    "BaMessage",
    "BaStart",
    "CachedDecoder",
    "DistributionPayload",
    "EchoMessage",
    "EpochKey",
    "Message",
    "PublicCredential",
    "RenewalRequest",
    "RenewalResponse",
    "RoundDistribution",
    "RoundToken",
    "SensingMessage",
    "TokenBundle",
    "Value",
    "VoteMessage",
    "decode",
    "encode",
    "encode_link",
    "frame_digest",
    "report_digest",
    "seal",
    "trailer_len",
    "unsigned_frame",
]
