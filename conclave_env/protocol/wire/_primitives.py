"""Binary codec primitives: bounded, little-endian, length-prefixed fields.

Every read is bounds-checked before any allocation, so a hostile length can never make the
decoder allocate more than the input it was given. Every failure is a ``ProtocolError``.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from conclave_env.errors import ConclaveError

MAGIC = b"CV"
VERSION = 1
HEADER = struct.Struct("<2sBBI")  # magic, version, type, payload length
MAX_MESSAGE = 1 << 22  # 4 MiB: far above any honest message
MAX_NAME = 64  # bytes of UTF-8
MAX_ENTRIES = 4096  # per list field
MAX_BLOB = 1 << 16  # ciphertexts
MAX_TRACKS = 4096

_F64 = struct.Struct("<d")
NAME_OUT: dict[str, bytes] = {}  # validated names -> encoded bytes (pure-function caches)
NAME_IN: dict[bytes, str] = {}


class ProtocolError(ConclaveError):
    """A malformed, oversized or otherwise undecodable wire message."""


class Writer:
    """Accumulates the fields of one message body."""

    __slots__ = ("parts",)

    def __init__(self) -> None:
        self.parts: list[bytes] = []

    def u8(self, v: int) -> None:
        self._int(v, 1)

    def u16(self, v: int) -> None:
        self._int(v, 2)

    def u32(self, v: int) -> None:
        self._int(v, 4)

    def _int(self, v: int, size: int) -> None:
        if type(v) is not int:
            if not isinstance(v, int | np.integer) or isinstance(v, bool):
                raise ProtocolError(f"expected an integer, got {v!r}")
            v = int(v)
        try:
            self.parts.append(v.to_bytes(size, "little"))
        except OverflowError as exc:
            raise ProtocolError(f"integer {v!r} does not fit in {size} unsigned bytes") from exc

    def flag(self, v: bool) -> None:
        self.parts.append(b"\x01" if v else b"\x00")

    def f64(self, v: float) -> None:
        v = float(v)
        if not math.isfinite(v):
            raise ProtocolError(f"non-finite float {v!r}")
        self.parts.append(_F64.pack(v))

    def fixed(self, b: bytes, size: int) -> None:
        if not isinstance(b, bytes | bytearray) or len(b) != size:
            raise ProtocolError(f"expected {size} bytes, got {len(b) if b is not None else None}")
        self.parts.append(bytes(b))

    def blob(self, b: bytes, limit: int = MAX_BLOB) -> None:
        if len(b) > limit:
            raise ProtocolError(f"blob of {len(b)} bytes over limit {limit}")
        self.u32(len(b))
        self.parts.append(bytes(b))

    def name(self, s: str) -> None:
        enc = NAME_OUT.get(s)
        if enc is None:
            if not isinstance(s, str):
                raise ProtocolError(f"name must be a string, got {type(s).__name__}")
            data = s.encode("utf-8")
            _check_name(s, len(data))
            enc = bytes([len(data)]) + data
            if len(NAME_OUT) < 4096:
                NAME_OUT[s] = enc
        self.parts.append(enc)

    def count(self, n: int) -> None:
        if n > MAX_ENTRIES:
            raise ProtocolError(f"{n} entries over limit {MAX_ENTRIES}")
        self.u16(n)

    def value(self, v: bytes | None) -> None:
        """A Bosco value: a 32-byte digest, or None (nothing received)."""
        if v is None:
            self.parts.append(b"\x00")
        else:
            self.parts.append(b"\x01")
            self.fixed(v, 32)

    def farray(self, a: np.ndarray, shape: tuple[int, ...]) -> None:
        """A float64 array of exactly ``shape``; finite values only."""
        arr = np.asarray(a)
        if arr.shape != shape:
            raise ProtocolError(f"array shape {arr.shape} != {shape}")
        arr = arr.astype("<f8", copy=False)
        if not np.isfinite(arr).all():
            raise ProtocolError("non-finite value in array")
        self.parts.append(arr.tobytes())

    def getvalue(self) -> bytes:
        return b"".join(self.parts)


def _check_name(s: str, nbytes: int) -> None:
    if not 0 < nbytes <= MAX_NAME:
        raise ProtocolError(f"name of {nbytes} bytes (1..{MAX_NAME} allowed)")
    if not s.isprintable():
        raise ProtocolError("name has non-printable characters")


class Reader:
    """Reads the fields of one message body; every overrun is a ``ProtocolError``."""

    __slots__ = ("data", "pos", "end")

    def __init__(self, data: bytes, start: int = 0, end: int | None = None) -> None:
        self.data = data
        self.pos = start
        self.end = len(data) if end is None else end

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > self.end:
            raise ProtocolError(f"truncated: need {n} bytes at offset {self.pos}")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, st: struct.Struct) -> tuple:
        """Several fixed-size fields at once (bounds-checked)."""
        pos = self.pos
        if pos + st.size > self.end:
            raise ProtocolError(f"truncated: need {st.size} bytes at offset {pos}")
        self.pos = pos + st.size
        return st.unpack_from(self.data, pos)

    def f64s(self, count: int) -> np.ndarray:
        """``count`` float64 values as a fresh writable array; finite values only."""
        pos, n = self.pos, 8 * count
        if count < 0 or pos + n > self.end:  # bounds-checked before allocating
            raise ProtocolError(f"truncated: need {n} bytes at offset {pos}")
        self.pos = pos + n
        arr = np.frombuffer(self.data, "<f8", count, pos).astype(np.float64)
        if not np.isfinite(arr).all():
            raise ProtocolError("non-finite value in array")
        return arr

    def u8(self) -> int:
        pos = self.pos
        if pos >= self.end:
            raise ProtocolError(f"truncated: need 1 bytes at offset {pos}")
        self.pos = pos + 1
        return self.data[pos]

    def u16(self) -> int:
        return int.from_bytes(self.take(2), "little")

    def u32(self) -> int:
        return int.from_bytes(self.take(4), "little")

    def flag(self) -> bool:
        b = self.u8()
        if b > 1:
            raise ProtocolError(f"bad boolean byte {b}")
        return b == 1

    def f64(self) -> float:
        v = _F64.unpack(self.take(8))[0]
        if not math.isfinite(v):
            raise ProtocolError("non-finite float")
        return v

    def fixed(self, size: int) -> bytes:
        return bytes(self.take(size))

    def blob(self, limit: int = MAX_BLOB) -> bytes:
        n = self.u32()
        if n > limit:
            raise ProtocolError(f"blob of {n} bytes over limit {limit}")
        return bytes(self.take(n))

    def name(self) -> str:
        pos = self.pos
        if pos >= self.end:
            raise ProtocolError(f"truncated: need 1 bytes at offset {pos}")
        n = self.data[pos]
        if pos + 1 + n > self.end:
            raise ProtocolError(f"truncated: need {n} bytes at offset {pos + 1}")
        raw = self.data[pos + 1 : pos + 1 + n]
        self.pos = pos + 1 + n
        hit = NAME_IN.get(raw)
        if hit is not None:
            return hit
        try:
            s = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ProtocolError("name is not valid UTF-8") from exc
        _check_name(s, n)
        if len(NAME_IN) < 4096:
            NAME_IN[bytes(raw)] = s
        return s

    def count(self) -> int:
        n = self.u16()
        if n > MAX_ENTRIES:
            raise ProtocolError(f"{n} entries over limit {MAX_ENTRIES}")
        return n

    def value(self) -> bytes | None:
        tag = self.u8()
        if tag == 0:
            return None
        if tag == 1:
            return self.fixed(32)
        raise ProtocolError(f"bad value tag {tag}")

    def farray(self, shape: tuple[int, ...]) -> np.ndarray:
        size = 1
        for s in shape:
            size *= s
        raw = self.take(8 * size)  # bounds-checked before allocating
        arr = np.frombuffer(raw, dtype="<f8").astype(np.float64).reshape(shape)
        if not np.isfinite(arr).all():
            raise ProtocolError("non-finite value in array")
        return arr

    def done(self) -> None:
        if self.pos != self.end:
            raise ProtocolError(f"{self.end - self.pos} trailing bytes")
