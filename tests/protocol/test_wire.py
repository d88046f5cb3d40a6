"""Wire format: exact round-trips, and decode raising only ProtocolError on bad input."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conclave_env.errors import ConclaveError
from conclave_env.protocol import ProtocolError, decode, encode
from conclave_env.protocol.wire import CachedDecoder, SensingMessage, encode_link
from conclave_env.report import SensingReport, TrackSet
from tests.protocol.conftest import Scenario

_SC = Scenario(seed=3)
for _r in range(3):
    _SC.step(_r)
SAMPLES: list[bytes] = list(
    {d for *_, d in (_SC.proto.setup_transcript + list(_SC.proto.last_transcript))}
)
KINDS = sorted({d[3] for d in SAMPLES})


def test_protocol_error_is_conclave_error():
    assert issubclass(ProtocolError, ConclaveError)


def test_every_message_type_present_and_round_trips():
    assert set(KINDS) >= {1, 2, 3, 6, 7, 9}
    for data in SAMPLES:
        msg = decode(data)
        assert encode(msg) == data


def _report(values: np.ndarray, k: int) -> SensingReport:
    v = values
    tracks = TrackSet(
        v[: 2 * k].reshape(k, 2),
        v[: 4 * k].reshape(k, 2, 2),
        v[: 2 * k].reshape(k, 2),
        v[: 2 * k].reshape(k, 2),
        v[:k],
        np.clip(np.abs(v[:k]), 0, 1),
    )
    return SensingReport(
        "cav_0", 7, float(v[0]), v[:3].copy(), v[:4].reshape(2, 2), float(v[1]), tracks
    )


finite = st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=True, width=64)


@settings(max_examples=300, deadline=None)
@given(st.lists(finite, min_size=12, max_size=40))
def test_report_float64_bit_exact(vals):
    v = np.array(vals, dtype=np.float64)
    k = len(v) // 4
    sample = decode(next(d for d in SAMPLES if d[3] == 1))
    msg = SensingMessage(7, "cav_0", sample.credential, sample.token, _report(v, k), bytes(64))
    back = decode(encode(msg))
    assert back.report.equals(msg.report)
    for name in ("position", "covariance", "velocity", "size", "heading", "confidence"):
        a, b = getattr(back.report.tracks, name), getattr(msg.report.tracks, name)
        assert a.tobytes() == np.ascontiguousarray(b, dtype="<f8").tobytes()
    assert struct.pack("<d", back.report.time) == struct.pack("<d", msg.report.time)


def _sensing() -> bytes:
    return next(d for d in SAMPLES if d[3] == 1)


def test_truncated_oversized_version_lengths_trailing():
    data = _sensing()
    for cut in (0, 1, 7, 8, 100, len(data) - 1):
        with pytest.raises(ProtocolError):
            decode(data[:cut])
    with pytest.raises(ProtocolError):
        decode(data + b"\x00")  # trailing byte (length field disagrees)
    fixed = data[:4] + struct.pack("<I", len(data) - 8 + 1) + data[8:] + b"\x00"
    with pytest.raises(ProtocolError):
        decode(fixed)  # length consistent, but a trailing byte inside the payload
    with pytest.raises(ProtocolError):
        decode(data[:2] + bytes([2]) + data[3:])  # wrong version
    with pytest.raises(ProtocolError):
        decode(b"XX" + data[2:])
    with pytest.raises(ProtocolError):
        decode(data[:3] + bytes([99]) + data[4:])  # unknown type
    with pytest.raises(ProtocolError):
        decode(b"CV\x01\x01" + struct.pack("<I", 1 << 30) + bytes(16))
    with pytest.raises(ProtocolError):
        decode(bytes(1 << 23))  # oversized


def test_nan_bad_utf8_bad_shapes_rejected():
    data = bytearray(_sensing())
    msg = decode(bytes(data))
    rep = msg.report
    nan_rep = SensingReport(
        rep.sender,
        rep.round,
        rep.time,
        np.array([np.nan, 0, 0]),
        rep.pose_cov,
        rep.speed,
        rep.tracks,
    )
    with pytest.raises(ProtocolError):
        encode(
            SensingMessage(msg.round, msg.sender, msg.credential, msg.token, nan_rep, msg.signature)
        )
    good = encode(msg)
    pose_at = good.index(np.asarray(rep.pose, "<f8").tobytes())
    bad = good[:pose_at] + struct.pack("<d", float("nan")) + good[pose_at + 8 :]
    with pytest.raises(ProtocolError):
        decode(bad)
    name_at = 8 + 4 + 1  # round u32, then the sender's length byte
    bad = good[:name_at] + b"\xff\xfe" + good[name_at + 2 :]
    with pytest.raises(ProtocolError):
        decode(bad)
    wrong_shape = SensingReport(
        rep.sender, rep.round, rep.time, np.zeros(4), rep.pose_cov, rep.speed, rep.tracks
    )
    with pytest.raises(ProtocolError):
        encode(
            SensingMessage(
                msg.round, msg.sender, msg.credential, msg.token, wrong_shape, msg.signature
            )
        )


def test_cached_decoder_matches_decode():
    dec = CachedDecoder()
    for data in SAMPLES:
        assert encode(dec(data)) == data == encode(decode(data))
    link = next(d for d in SAMPLES if d[3] == 2)
    m = decode(link)
    frames = encode_link(m, [m.receiver, "x" * 64], lambda r, f: bytes(16))
    for fr in frames:
        assert encode(dec(fr)) == fr


def _only_protocol_error(data: bytes) -> None:
    try:
        decode(data)
    except ProtocolError:
        pass
    try:
        CachedDecoder()(data)
    except ProtocolError:
        pass


@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=600))
def test_decode_random_bytes(data):
    _only_protocol_error(data)
    _only_protocol_error(b"CV\x01" + data[:1] + struct.pack("<I", max(0, len(data) - 1)) + data[1:])


mutation = st.tuples(
    st.sampled_from(range(len(SAMPLES))),
    st.lists(
        st.tuples(st.integers(0, 1 << 20), st.integers(0, 255), st.sampled_from("sdi")),
        min_size=1,
        max_size=4,
    ),
)


def _mutate(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for pos, val, op in ops:
        p = pos % (len(b) + 1)
        if op == "s" and b:
            b[p % len(b)] = val
        elif op == "d" and b:
            del b[p % len(b) : p % len(b) + 1 + val % 8]
        else:
            b[p:p] = bytes([val]) * (1 + val % 4)
    return bytes(b)


@settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutation)
def test_decode_mutated_real_messages(case):
    idx, ops = case
    _only_protocol_error(_mutate(SAMPLES[idx], ops))


@pytest.mark.slow
@settings(max_examples=50_000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutation)
def test_decode_mutated_real_messages_slow(case):
    idx, ops = case
    _only_protocol_error(_mutate(SAMPLES[idx], ops))
