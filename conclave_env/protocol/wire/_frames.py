"""Every wire message of the protocol, and its exact binary form.

Frame: ``b"CV" | version u8 | type u8 | payload length u32 | body | trailer``. The trailer is an
Ed25519 signature (64 bytes) for signed messages, an HMAC tag (16 bytes) for link-authenticated
ones, or absent for inner payloads that travel only encrypted. ``encode``/``decode`` round-trip
exactly; ``decode`` raises ``ProtocolError`` and nothing else on malformed input. The bodies
are in _bodies.py, the field groups they share in _fields.py.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from conclave_env.protocol.wire import _bodies as b
from conclave_env.protocol.wire._fields import w_report
from conclave_env.protocol.wire._messages import (
    SIG,
    TAG,
    BaMessage,
    BaStart,
    DistributionPayload,
    EchoMessage,
    Message,
    RenewalRequest,
    RenewalResponse,
    RoundDistribution,
    SensingMessage,
    TokenBundle,
    VoteMessage,
)
from conclave_env.protocol.wire._primitives import (
    HEADER,
    MAGIC,
    MAX_MESSAGE,
    VERSION,
    ProtocolError,
    Reader,
    Writer,
)
from conclave_env.report import SensingReport


@dataclass(frozen=True)
class _Kind:
    code: int
    trailer_field: str | None  # "signature" | "tag" | None
    trailer_len: int
    write: Callable[[Writer, Any], None]
    read: Callable[[Reader, bytes], Any]


KINDS: dict[type, _Kind] = {
    SensingMessage: _Kind(1, "signature", SIG, b.w_sensing, b.r_sensing),
    EchoMessage: _Kind(2, "tag", TAG, b.w_echo, b.r_echo),
    VoteMessage: _Kind(3, "tag", TAG, b.w_vote, b.r_vote),
    BaStart: _Kind(4, "signature", SIG, b.w_ba_start, b.r_ba_start),
    BaMessage: _Kind(5, "tag", TAG, b.w_ba, b.r_ba),
    RenewalRequest: _Kind(6, "signature", SIG, b.w_req, b.r_req),
    RenewalResponse: _Kind(7, "signature", SIG, b.w_resp, b.r_resp),
    TokenBundle: _Kind(8, None, 0, b.w_bundle, b.r_bundle),
    RoundDistribution: _Kind(9, "signature", SIG, b.w_dist, b.r_dist),
    DistributionPayload: _Kind(10, None, 0, b.w_payload, b.r_payload),
}
_BY_CODE = {k.code: k for k in KINDS.values()}
_ENCODE_ERRORS = (TypeError, AttributeError, ValueError, OverflowError)


def _body(kind: _Kind, message: Message) -> bytes:
    w = Writer()
    try:
        kind.write(w, message)
    except ProtocolError:
        raise
    except _ENCODE_ERRORS as exc:
        raise ProtocolError(f"cannot encode {type(message).__name__}: {exc}") from exc
    return w.getvalue()


def _frame(kind: _Kind, body: bytes, trailer_len: int) -> bytes:
    length = len(body) + trailer_len
    if length + HEADER.size > MAX_MESSAGE:
        raise ProtocolError(f"message of {length} bytes over limit {MAX_MESSAGE}")
    return HEADER.pack(MAGIC, VERSION, kind.code, length) + body


def encode(message: Message) -> bytes:
    """The exact wire bytes of ``message``; raises ProtocolError if a field cannot be encoded."""
    kind = KINDS.get(type(message))
    if kind is None:
        raise ProtocolError(f"not a protocol message: {type(message).__name__}")
    body = _body(kind, message)
    if kind.trailer_field is None:
        return _frame(kind, body, 0)
    w = Writer()
    try:
        w.fixed(getattr(message, kind.trailer_field), kind.trailer_len)
    except _ENCODE_ERRORS as exc:
        if isinstance(exc, ProtocolError):
            raise
        raise ProtocolError(f"cannot encode {type(message).__name__}: {exc}") from exc
    return _frame(kind, body, kind.trailer_len) + w.getvalue()


def decode(data: bytes) -> Message:
    """Parse one wire message; ProtocolError on any malformed input, never another exception."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ProtocolError(f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) > MAX_MESSAGE:
        raise ProtocolError(f"message of {len(data)} bytes over limit {MAX_MESSAGE}")
    if len(data) < HEADER.size:
        raise ProtocolError("truncated header")
    magic, version, code, length = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError("bad magic")
    if version != VERSION:
        raise ProtocolError(f"unsupported version {version}")
    kind = _BY_CODE.get(code)
    if kind is None:
        raise ProtocolError(f"unknown message type {code}")
    if length != len(data) - HEADER.size:
        raise ProtocolError(f"length field {length} != payload of {len(data) - HEADER.size}")
    end = len(data) - kind.trailer_len
    if end < HEADER.size:
        raise ProtocolError("truncated trailer")
    r = Reader(data, HEADER.size, end)
    try:
        msg = kind.read(r, data[end:])
    except ProtocolError:
        raise
    except (ValueError, IndexError, TypeError, OverflowError, MemoryError) as exc:
        raise ProtocolError(f"malformed {kind.read.__name__}: {exc}") from exc
    r.done()
    return msg


def trailer_len(data: bytes) -> int:
    """Length of the signature/tag trailer of an encoded message (0 if none or unknown)."""
    if len(data) < HEADER.size:
        return 0
    kind = _BY_CODE.get(data[3])
    return kind.trailer_len if kind is not None else 0


def frame_digest(data: bytes) -> bytes:
    """SHA-256 of a frame without its trailer: what its signature or tag authenticates."""
    return hashlib.sha256(data[: len(data) - trailer_len(data)]).digest()


def report_digest(report: SensingReport) -> bytes:
    """Content digest of a report alone (used by replay detection)."""
    w = Writer()
    w_report(w, report)
    return hashlib.sha256(b"conclave/v1/report" + w.getvalue()).digest()


def seal(message: Message, make_trailer: Callable[[bytes], bytes]) -> tuple[bytes, bytes]:
    """Encode once, authenticate the frame digest, append the trailer: (wire bytes, digest).

    The trailer field of ``message`` is ignored (it is what gets computed)."""
    kind = KINDS[type(message)]
    head = _frame(kind, _body(kind, message), kind.trailer_len)
    digest = hashlib.sha256(head).digest()
    trailer = make_trailer(digest)
    if len(trailer) != kind.trailer_len:
        raise ProtocolError(f"trailer of {len(trailer)} bytes, expected {kind.trailer_len}")
    return head + trailer, digest
