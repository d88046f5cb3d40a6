"""The protocol's wire format: every message, its exact binary form, and the link frames.

Frame: ``b"CV" | version u8 | type u8 | payload length u32 | body | trailer``. The trailer is an
Ed25519 signature (64 bytes) for signed messages, an HMAC tag (16 bytes) for link-authenticated
ones, or absent for inner payloads that travel only encrypted. ``encode``/``decode`` round-trip
exactly; ``decode`` raises ``ProtocolError`` and nothing else on malformed input.

Behind this face: ``_primitives`` (bounded readers and writers, the frame header and limits),
``_messages`` (the messages as frozen dataclasses), ``_fields`` (field groups several bodies
share: credential, token, report, value lists), ``_bodies`` (each message's body),
``_frames`` (whole frames: encode, decode, seal, digests) and ``_links`` (echo, vote and BA
frames encoded and parsed once per sender).
"""

from conclave_env.protocol.wire._fields import token_digest
from conclave_env.protocol.wire._frames import (
    decode,
    encode,
    frame_digest,
    report_digest,
    seal,
)
from conclave_env.protocol.wire._links import (
    CachedDecoder,
    encode_link,
    link_common,
    link_head,
    link_heads,
    name_bytes,
)
from conclave_env.protocol.wire._messages import (
    SIG,
    TAG,
    BaMessage,
    BaStart,
    DistributionPayload,
    EchoMessage,
    EpochKey,
    FrozenValue,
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
    immutable,
)
from conclave_env.protocol.wire._primitives import (
    HEADER,
    MAGIC,
    MAX_MESSAGE,
    VERSION,
    ProtocolError,
)

__all__ = [
    "HEADER",
    "MAGIC",
    "MAX_MESSAGE",
    "SIG",
    "TAG",
    "VERSION",
    "BaMessage",
    "BaStart",
    "CachedDecoder",
    "DistributionPayload",
    "EchoMessage",
    "EpochKey",
    "FrozenValue",
    "Message",
    "ProtocolError",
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
    "immutable",
    "link_common",
    "link_head",
    "link_heads",
    "name_bytes",
    "report_digest",
    "seal",
    "token_digest",
]
