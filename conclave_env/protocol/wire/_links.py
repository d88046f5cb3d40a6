"""Link frames (echo, vote, BA): encoded once per sender, parsed once per sender.

They differ between receivers only in the receiver name (first field) and the tag (trailer).
"""

from __future__ import annotations

import struct
from collections.abc import Callable

from conclave_env.protocol.wire._bodies import (
    mk_ba,
    mk_echo,
    mk_vote,
    r_ba_common,
    r_echo_common,
    r_vote_common,
    w_ba_common,
    w_echo_common,
    w_vote_common,
)
from conclave_env.protocol.wire._frames import KINDS, decode
from conclave_env.protocol.wire._messages import TAG, BaMessage, EchoMessage, Message, VoteMessage
from conclave_env.protocol.wire._primitives import (
    HEADER,
    MAGIC,
    MAX_MESSAGE,
    NAME_IN,
    NAME_OUT,
    VERSION,
    ProtocolError,
    Reader,
    Writer,
)

_LINK = {
    EchoMessage: (w_echo_common, r_echo_common, mk_echo),
    VoteMessage: (w_vote_common, r_vote_common, mk_vote),
    BaMessage: (w_ba_common, r_ba_common, mk_ba),
}
_LINK_BY_CODE = {KINDS[c].code: v for c, v in _LINK.items()}
_HEAD = HEADER.size
_MIN_LINK = _HEAD + 1 + TAG
_PREFIX = MAGIC + bytes([VERSION])
_U32 = struct.Struct("<I")
_HEADER_PACK = HEADER.pack


def _name_bytes(name: str) -> bytes:
    enc = NAME_OUT.get(name)
    if enc is None:
        w = Writer()
        w.name(name)  # validates (and memoizes)
        enc = w.parts[0]
    return enc


def link_common(template: EchoMessage | VoteMessage | BaMessage) -> tuple[int, bytes]:
    """(type code, common part) of ``template``: its frame to receiver r, without the tag,
    is ``link_head(code, name_bytes(r), common)``."""
    w = Writer()
    _LINK[type(template)][0](w, template)
    return KINDS[type(template)].code, w.getvalue()


def name_bytes(name: str) -> bytes:
    """The encoded (validated) receiver name field."""
    return _name_bytes(name)


def link_head(code: int, name: bytes, common: bytes) -> bytes:
    length = len(name) + len(common) + TAG
    if length + _HEAD > MAX_MESSAGE:
        raise ProtocolError(f"message of {length} bytes over limit {MAX_MESSAGE}")
    return _HEADER_PACK(MAGIC, VERSION, code, length) + name + common


def link_heads(
    template: EchoMessage | VoteMessage | BaMessage, receivers: list[str]
) -> list[bytes]:
    """The frame of ``template`` to each receiver without its tag (what the tag covers)."""
    code, common = link_common(template)
    return [link_head(code, _name_bytes(r), common) for r in receivers]


def encode_link(
    template: EchoMessage | VoteMessage | BaMessage,
    receivers: list[str],
    tag_for: Callable[[str, bytes], bytes],
) -> list[bytes]:
    """``encode(replace(template, receiver=r, tag=tag_for(r, frame)))`` for each receiver r,
    where ``frame`` is the encoded frame without its tag (what the tag authenticates)."""
    out = []
    for r, head in zip(receivers, link_heads(template, receivers), strict=True):
        tag = tag_for(r, head)
        if len(tag) != TAG:
            raise ProtocolError("bad tag length")
        out.append(head + tag)
    return out


class CachedDecoder:
    """``decode`` with memoization: by whole frame, and by common part for link frames.

    Decoding is a pure function of the bytes, so a simulation may share one cache between all
    receivers. Results equal ``decode(data)`` exactly, errors included. Link frames are not
    memoized whole (each receiver's differs in name and tag): only their common part is.
    """

    def __init__(self, limit: int = 100_000) -> None:
        self._frames: dict[bytes, Message | ProtocolError] = {}
        self._commons: dict[tuple[int, bytes], tuple | ProtocolError] = {}
        self._limit = limit

    def clear(self) -> None:
        """Forget every cached parse (a round's frames are not seen again in later rounds)."""
        self._frames.clear()
        self._commons.clear()

    def __call__(self, data: bytes) -> Message:
        hit = self.lookup(data)
        if isinstance(hit, ProtocolError):
            raise hit
        return hit

    def lookup(self, data: bytes) -> Message | ProtocolError:
        """``decode(data)``, or the ProtocolError it raises (returned, not raised)."""
        if type(data) is not bytes:
            return self._decode(data)  # not hashable, or not bytes at all: no caching
        if len(data) >= _MIN_LINK:
            link = _LINK_BY_CODE.get(data[3])
            if link is not None:
                return self._link(data, link)
        hit = self._frames.get(data)
        if hit is None:
            hit = self._decode(data)
            if len(self._frames) > self._limit:
                self._frames.clear()
            self._frames[data] = hit
        return hit

    @staticmethod
    def _decode(data: bytes) -> Message | ProtocolError:
        try:
            return decode(data)
        except ProtocolError as exc:
            return exc

    def _link(self, data: bytes, link: tuple) -> Message | ProtocolError:
        n = len(data)
        if n > MAX_MESSAGE or data[:3] != _PREFIX or _U32.unpack_from(data, 4)[0] != n - _HEAD:
            return self._decode(data)  # the precise error
        end = n - TAG
        start = _HEAD + 1 + data[_HEAD]
        if start > end:
            return self._decode(data)
        receiver = NAME_IN.get(data[_HEAD + 1 : start])
        if receiver is None:
            try:
                receiver = Reader(data, _HEAD, start).name()
            except ProtocolError as exc:
                return exc
        key = (data[3], data[start:end])
        common = self._commons.get(key)
        if common is None:
            common = self._common(key)
        if isinstance(common, ProtocolError):
            return common
        return link[2](receiver, common, data[end:])

    def _common(self, key: tuple[int, bytes]) -> tuple | ProtocolError:
        rc = Reader(key[1])
        try:
            common = _LINK_BY_CODE[key[0]][1](rc)
            rc.done()
        except ProtocolError as exc:
            common = exc
        except (ValueError, IndexError, TypeError, OverflowError) as exc:
            common = ProtocolError(f"malformed frame: {exc}")
        if len(self._commons) > self._limit:
            self._commons.clear()
        self._commons[key] = common
        return common
