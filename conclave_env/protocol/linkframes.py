"""Link frames (echo, vote, BA): encoded once per sender, parsed once per sender.

They differ between receivers only in the receiver name (first field) and the tag (trailer).
"""

from __future__ import annotations

from collections.abc import Callable

from conclave_env.protocol.bodies import (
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
from conclave_env.protocol.codec import _KINDS, decode
from conclave_env.protocol.schema import TAG, BaMessage, EchoMessage, Message, VoteMessage
from conclave_env.protocol.wire import (
    HEADER,
    MAGIC,
    MAX_MESSAGE,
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
_LINK_BY_CODE = {_KINDS[c].code: v for c, v in _LINK.items()}
_HEAD = HEADER.size
_MIN_LINK = _HEAD + 1 + TAG
_PREFIX = MAGIC + bytes([VERSION])


def _name_bytes(name: str) -> bytes:
    w = Writer()
    w.name(name)  # validated, and memoized in wire.py
    return w.parts[0]


def encode_link(template: EchoMessage | VoteMessage | BaMessage, receivers: list[str],
                tag_for: Callable[[str, bytes], bytes]) -> list[bytes]:
    """``encode(replace(template, receiver=r, tag=tag_for(r, frame)))`` for each receiver r,
    where ``frame`` is the encoded frame without its tag (what the tag authenticates)."""
    code = _KINDS[type(template)].code
    w = Writer()
    _LINK[type(template)][0](w, template)
    common = w.getvalue()
    pack = HEADER.pack
    out = []
    for r in receivers:
        name = _name_bytes(r)
        length = len(name) + len(common) + TAG
        if length + _HEAD > MAX_MESSAGE:
            raise ProtocolError(f"message of {length} bytes over limit {MAX_MESSAGE}")
        head = pack(MAGIC, VERSION, code, length) + name + common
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

    def __call__(self, data: bytes) -> Message:
        if type(data) is bytes and len(data) >= _MIN_LINK and data[3] in _LINK_BY_CODE:
            hit = self._link(data)
        else:
            hit = self._frames.get(data)
            if hit is None:
                hit = self._decode(data)
                if len(self._frames) > self._limit:
                    self._frames.clear()
                self._frames[data] = hit
        if isinstance(hit, ProtocolError):
            raise hit
        return hit

    @staticmethod
    def _decode(data: bytes) -> Message | ProtocolError:
        try:
            return decode(data)
        except ProtocolError as exc:
            return exc

    def _link(self, data: bytes) -> Message | ProtocolError:
        n = len(data)
        if (n > MAX_MESSAGE or data[:3] != _PREFIX
                or int.from_bytes(data[4:8], "little") != n - _HEAD):
            return self._decode(data)  # the precise error
        end = n - TAG
        rlen = data[_HEAD]
        start = _HEAD + 1 + rlen
        if start > end:
            return self._decode(data)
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
        return _LINK_BY_CODE[key[0]][2](receiver, common, data[end:])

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
