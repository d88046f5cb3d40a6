"""Field groups shared by several message bodies: credential, token, report, value lists.

Fixed-size runs of fields are read with one ``struct`` unpack and float blocks with one
``numpy.frombuffer``; a report's tracks are one contiguous float64 block (no per-track loop).
Credentials and tokens are immutable and reused round after round, so their encodings are
memoized per object (by identity, the object kept alive with its bytes).
"""

from __future__ import annotations

import hashlib
import math
import struct

import numpy as np

from conclave_env.protocol.wire._messages import (
    CHAL_BYTES,
    KEY,
    SIG,
    UUID,
    EpochKey,
    PublicCredential,
    RoundToken,
    Value,
)
from conclave_env.protocol.wire._primitives import (
    MAX_ENTRIES,
    MAX_TRACKS,
    NAME_IN,
    NAME_OUT,
    ProtocolError,
    Reader,
    Writer,
)
from conclave_env.report import SensingReport, TrackSet

_CRED = struct.Struct(f"<{UUID}s{KEY}s{KEY}s{CHAL_BYTES}s{SIG}s{SIG}s")
_TOKEN_TAIL = struct.Struct(f"<I{UUID}s{KEY}s{KEY}s32sd{SIG}s")
_EPOCH_KEY = struct.Struct(f"<I{UUID}s{KEY}s{SIG}s{SIG}s")
_U32 = struct.Struct("<I")
_U32F64 = struct.Struct("<Id")
_U16 = struct.Struct("<H")
_MEMO_LIMIT = 4096
_memo: dict[int, tuple[object, bytes]] = {}


def _memoized(obj: object, write) -> bytes:
    """``write(obj)``'s bytes, memoized by identity for objects whose fields are all
    immutable (str/int/float/bytes), so the cached bytes can never go stale."""
    hit = _memo.get(id(obj))
    if hit is not None and hit[0] is obj:
        return hit[1]
    w = Writer()
    write(w, obj)
    enc = w.getvalue()
    fields = getattr(obj, "__dict__", None)
    if fields is not None and all(type(v) in (str, int, float, bytes) for v in fields.values()):
        if len(_memo) >= _MEMO_LIMIT:
            _memo.clear()
        _memo[id(obj)] = (obj, enc)
    return enc


# --- credential and token -----------------------------------------------------------------
def _write_cred(w: Writer, c: PublicCredential) -> None:
    w.fixed(c.uuid, UUID)
    w.fixed(c.sign_pub, KEY)
    w.fixed(c.kx_pub, KEY)
    w.fixed(c.chal, CHAL_BYTES)
    w.fixed(c.cert_mnf, SIG)
    w.fixed(c.cert_gov, SIG)


def w_cred(w: Writer, c: PublicCredential) -> None:
    w.parts.append(_memoized(c, _write_cred))


def r_cred(r: Reader) -> PublicCredential:
    return PublicCredential(*r.unpack(_CRED))


def _write_token(w: Writer, t: RoundToken) -> None:
    w.name(t.name)
    w.u32(t.epoch)
    w.fixed(t.uuid, UUID)
    w.fixed(t.sign_pub, KEY)
    w.fixed(t.kx_pub, KEY)
    w.fixed(t.chal_digest, 32)
    w.f64(t.issued_at)
    w.fixed(t.signature, SIG)


def w_token(w: Writer, t: RoundToken) -> None:
    w.parts.append(_memoized(t, _write_token))


def r_token(r: Reader) -> RoundToken:
    name = r.name()
    epoch, uuid, sign_pub, kx_pub, chal_digest, issued_at, sig = r.unpack(_TOKEN_TAIL)
    if not math.isfinite(issued_at):
        raise ProtocolError("non-finite float")
    return RoundToken(name, epoch, uuid, sign_pub, kx_pub, chal_digest, issued_at, sig)


def token_digest(t: RoundToken) -> bytes:
    """What the round key signs in a token: every field but the signature."""
    w = Writer()
    w.name(t.name)
    w.u32(t.epoch)
    for b in (t.uuid, t.sign_pub, t.kx_pub, t.chal_digest):
        w.parts.append(b)
    w.f64(t.issued_at)
    return hashlib.sha256(b"conclave/v1/token" + w.getvalue()).digest()


def w_epoch_key(w: Writer, k: EpochKey) -> None:
    w.u32(k.epoch)
    w.fixed(k.uuid_r, UUID)
    w.fixed(k.round_pub, KEY)
    w.fixed(k.att_mnf, SIG)
    w.fixed(k.att_gov, SIG)


def r_epoch_key(r: Reader) -> EpochKey:
    return EpochKey(*r.unpack(_EPOCH_KEY))


# --- sensing report -----------------------------------------------------------------------
# name | round u32 | time, pose (3), pose_cov (2x2), speed: 9 f64 | k u32 | tracks: 12k f64,
# column blocks position (k,2), covariance (k,2,2), velocity (k,2), size (k,2), heading (k,),
# confidence (k,)
_TRACK_COLS = (2, 4, 2, 2, 1, 1)
_TRACK_SHAPES = ((2,), (2, 2), (2,), (2,), (), ())
_PER_TRACK = sum(_TRACK_COLS)
_HEAD_F64 = 9


_F8 = np.dtype("<f8")
_NATIVE = _F8 == np.dtype(np.float64) and _F8.isnative


def _unit(conf: np.ndarray) -> bool:
    """All of ``conf`` (finite, non-empty) in [0, 1]; plain floats beat numpy reductions for
    the few tracks of a typical report."""
    if conf.shape[0] <= 64:
        c = conf.tolist()
        return min(c) >= 0.0 and max(c) <= 1.0
    return bool(conf.min() >= 0.0 and conf.max() <= 1.0)


def _flat(a, shape: tuple[int, ...]) -> np.ndarray:
    arr = a if type(a) is np.ndarray else np.asarray(a)
    if arr.shape != shape:
        raise ProtocolError(f"array shape {arr.shape} != {shape}")
    return arr.ravel()


def w_report(w: Writer, rep: SensingReport) -> None:
    w.name(rep.sender)
    w.u32(rep.round)
    time, speed = float(rep.time), float(rep.speed)
    tr = rep.tracks
    k = len(tr)
    if k > MAX_TRACKS:
        raise ProtocolError(f"{k} tracks over limit {MAX_TRACKS}")
    block = np.concatenate(
        (
            (time,),
            _flat(rep.pose, (3,)),
            _flat(rep.pose_cov, (2, 2)),
            (speed,),
            _flat(tr.position, (k, 2)),
            _flat(tr.covariance, (k, 2, 2)),
            _flat(tr.velocity, (k, 2)),
            _flat(tr.size, (k, 2)),
            _flat(tr.heading, (k,)),
            _flat(tr.confidence, (k,)),
        )
    ).astype(_F8, copy=False)
    if not np.isfinite(block).all():
        raise ProtocolError("non-finite value in report")
    if k and not _unit(block[-k:]):
        raise ProtocolError("confidence outside [0, 1]")
    raw = block.tobytes()
    w.parts += (raw[: 8 * _HEAD_F64], _U32.pack(k), raw[8 * _HEAD_F64 :])


def r_report(r: Reader) -> SensingReport:
    sender = r.name()
    (rnd,) = r.unpack(_U32)
    data, pos = r.data, r.pos
    if pos + 8 * _HEAD_F64 + 4 > r.end:
        raise ProtocolError(f"truncated report at offset {pos}")
    tail = pos + 8 * _HEAD_F64
    (k,) = _U32.unpack_from(data, tail)
    if k > MAX_TRACKS:
        raise ProtocolError(f"{k} tracks over limit {MAX_TRACKS}")
    stop = tail + 4 + 8 * _PER_TRACK * k
    if stop > r.end:  # bounds-checked before allocating
        raise ProtocolError(f"truncated: need {stop - tail - 4} bytes at offset {tail + 4}")
    r.pos = stop
    # one writable float64 copy of head and tracks, viewed as the report's arrays
    vals = np.frombuffer(bytearray(data[pos:tail] + data[tail + 4 : stop]), _F8)
    if not _NATIVE:
        vals = vals.astype(np.float64)
    if not np.isfinite(vals).all():
        raise ProtocolError("non-finite value in array")
    parts, at = [], _HEAD_F64
    for cols, tail_shape in zip(_TRACK_COLS, _TRACK_SHAPES, strict=True):
        parts.append(vals[at : at + k * cols].reshape((k, *tail_shape)))
        at += k * cols
    if k and not _unit(parts[-1]):
        raise ProtocolError("confidence outside [0, 1]")
    head = vals[:_HEAD_F64].tolist()
    return SensingReport(
        sender, rnd, head[0], vals[1:4], vals[4:8].reshape(2, 2), head[8], TrackSet(*parts)
    )


# --- Bosco value lists --------------------------------------------------------------------
_ABSENT = b"\x00"
_PRESENT = b"\x01"


def _value_bytes(v: Value) -> bytes:
    if v is None:
        return _ABSENT
    if type(v) is not bytes or len(v) != 32:
        if not isinstance(v, bytes | bytearray) or len(v) != 32:
            raise ProtocolError(f"expected 32 bytes, got {len(v) if v is not None else None}")
        v = bytes(v)
    return _PRESENT + v


def _count(w: Writer, n: int) -> None:
    if n > MAX_ENTRIES:
        raise ProtocolError(f"{n} entries over limit {MAX_ENTRIES}")
    w.parts.append(_U16.pack(n))


def w_values(w: Writer, entries: tuple[tuple[str, Value], ...]) -> None:
    """(name, value) entries: u16 count, then per entry name | tag u8 | digest (if tag 1)."""
    _w_entries(w, entries, False)


def w_flagged_values(w: Writer, entries: tuple[tuple[str, Value, bool], ...]) -> None:
    """(name, value, decided) entries: like ``w_values`` with a boolean byte per entry."""
    _w_entries(w, entries, True)


def _w_entries(w: Writer, entries: tuple, flagged: bool) -> None:
    """The writer of ``w_values`` and ``w_flagged_values`` (one loop, inlined for speed)."""
    _count(w, len(entries))
    parts = w.parts
    known = NAME_OUT.get  # validated names (``Writer.name`` looks there first)
    for entry in entries:
        name, v = entry[0], entry[1]
        enc = known(name)
        if enc is None:
            w.name(name)
        else:
            parts.append(enc)
        if type(v) is bytes and len(v) == 32:  # ``_value_bytes``' common case
            parts.append(_PRESENT + v)
        else:
            parts.append(_value_bytes(v))
        if flagged:
            parts.append(b"\x01" if entry[2] else b"\x00")


def _r_entries(r: Reader, flagged: bool) -> tuple:
    """Parse (name, value[, flag]) entries inline: one pass over the bytes, few calls."""
    n = r.count()
    data, pos, end = r.data, r.pos, r.end
    names = NAME_IN
    out = []
    for _ in range(n):
        if pos >= end:
            raise ProtocolError(f"truncated: need 1 bytes at offset {pos}")
        at = pos + 1 + data[pos]
        name = names.get(data[pos + 1 : at])
        if name is None:
            r.pos = pos
            name = r.name()  # validates, or raises the precise error
        if at >= end:
            raise ProtocolError(f"truncated: need 1 bytes at offset {at}")
        tag = data[at]
        if tag == 0:
            v, pos = None, at + 1
        elif tag == 1:
            pos = at + 33
            if pos > end:
                raise ProtocolError(f"truncated: need 32 bytes at offset {at + 1}")
            v = data[at + 1 : pos]
        else:
            raise ProtocolError(f"bad value tag {tag}")
        if flagged:
            if pos >= end:
                raise ProtocolError(f"truncated: need 1 bytes at offset {pos}")
            b = data[pos]
            if b > 1:
                raise ProtocolError(f"bad boolean byte {b}")
            pos += 1
            out.append((name, v, b == 1))
        else:
            out.append((name, v))
    r.pos = pos
    return tuple(out)


def r_values(r: Reader) -> tuple[tuple[str, Value], ...]:
    return _r_entries(r, False)


def r_flagged_values(r: Reader) -> tuple[tuple[str, Value, bool], ...]:
    return _r_entries(r, True)
