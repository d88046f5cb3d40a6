"""The body of every message type (everything between the frame header and the trailer).

``w_*`` writes a message's fields, ``r_*`` reads them back given the trailer. Link frames
(echo, vote, BA) are a receiver name followed by a ``common`` part shared by all receivers of
one sender's frame; their ``*_common`` / ``mk_*`` pieces let _links.py encode and parse
that common part once per sender.
"""

from __future__ import annotations

import struct

from conclave_env.protocol.wire._fields import (
    r_cred,
    r_epoch_key,
    r_flagged_values,
    r_report,
    r_token,
    r_values,
    w_cred,
    w_epoch_key,
    w_flagged_values,
    w_report,
    w_token,
    w_values,
)
from conclave_env.protocol.wire._messages import (
    AEAD_NONCE,
    CHAL_BYTES,
    KEY,
    NONCE,
    SIG,
    UUID,
    BaMessage,
    BaStart,
    DistributionPayload,
    EchoMessage,
    RenewalRequest,
    RenewalResponse,
    RoundDistribution,
    SensingMessage,
    TokenBundle,
    VoteMessage,
)
from conclave_env.protocol.wire._primitives import ProtocolError, Reader, Writer

_U32 = struct.Struct("<I")
_U32X2 = struct.Struct("<II")
_PAYLOAD = struct.Struct(f"<{CHAL_BYTES}s{KEY}s{KEY}s{SIG}s")


# --- consensus round ----------------------------------------------------------------------
def w_sensing(w: Writer, m: SensingMessage) -> None:
    w.u32(m.round)
    w.name(m.sender)
    w_cred(w, m.credential)
    w_token(w, m.token)
    w_report(w, m.report)


def r_sensing(r: Reader, trailer: bytes) -> SensingMessage:
    (rnd,) = r.unpack(_U32)
    return SensingMessage(rnd, r.name(), r_cred(r), r_token(r), r_report(r), trailer)


def w_echo_common(w: Writer, m: EchoMessage) -> None:
    w.u32(m.round)
    w.name(m.sender)
    w_values(w, m.entries)


def r_echo_common(r: Reader) -> tuple:
    (rnd,) = r.unpack(_U32)
    return (rnd, r.name(), r_values(r))


def mk_echo(receiver: str, common: tuple, trailer: bytes) -> EchoMessage:
    return EchoMessage(common[0], common[1], receiver, common[2], trailer)


def w_vote_common(w: Writer, m: VoteMessage) -> None:
    w.u32(m.round)
    w.name(m.sender)
    w_flagged_values(w, m.entries)


def r_vote_common(r: Reader) -> tuple:
    (rnd,) = r.unpack(_U32)
    return (rnd, r.name(), r_flagged_values(r))


def mk_vote(receiver: str, common: tuple, trailer: bytes) -> VoteMessage:
    return VoteMessage(common[0], common[1], receiver, common[2], trailer)


def w_ba_common(w: Writer, m: BaMessage) -> None:
    if not 1 <= m.step <= 3:
        raise ProtocolError(f"bad BA step {m.step}")
    w.u32(m.round)
    w.name(m.sender)
    w.u8(m.phase)
    w.u8(m.step)
    w_values(w, m.entries)


def r_ba_common(r: Reader) -> tuple:
    (rnd,) = r.unpack(_U32)
    sender, phase, step = r.name(), r.u8(), r.u8()
    if not 1 <= step <= 3:
        raise ProtocolError(f"bad BA step {step}")
    return (rnd, sender, phase, step, r_values(r))


def mk_ba(receiver: str, common: tuple, trailer: bytes) -> BaMessage:
    return BaMessage(common[0], common[1], receiver, common[2], common[3], common[4], trailer)


def _link_body(kind: str, write_common, read_common, make):
    def w_body(w: Writer, m) -> None:
        w.name(m.receiver)
        write_common(w, m)

    def r_body(r: Reader, trailer: bytes):
        receiver = r.name()
        return make(receiver, read_common(r), trailer)

    w_body.__name__, r_body.__name__ = f"w_{kind}", f"r_{kind}"
    return w_body, r_body


w_echo, r_echo = _link_body("echo", w_echo_common, r_echo_common, mk_echo)
w_vote, r_vote = _link_body("vote", w_vote_common, r_vote_common, mk_vote)
w_ba, r_ba = _link_body("ba", w_ba_common, r_ba_common, mk_ba)


def w_ba_start(w: Writer, m: BaStart) -> None:
    w.u32(m.round)
    w.u32(m.epoch)
    w.count(len(m.senders))
    for s in m.senders:
        w.name(s)


def r_ba_start(r: Reader, trailer: bytes) -> BaStart:
    rnd, epoch = r.unpack(_U32X2)
    return BaStart(rnd, epoch, tuple(r.name() for _ in range(r.count())), trailer)


# --- renewal and distribution -------------------------------------------------------------
def w_req(w: Writer, m: RenewalRequest) -> None:
    w.name(m.name)
    w_cred(w, m.credential)
    w.u32(m.epoch)
    w.fixed(m.nonce, NONCE)
    w.f64(m.time)
    w.fixed(m.proof, 32)


def r_req(r: Reader, trailer: bytes) -> RenewalRequest:
    return RenewalRequest(
        r.name(), r_cred(r), r.u32(), r.fixed(NONCE), r.f64(), r.fixed(32), trailer
    )


def w_resp(w: Writer, m: RenewalResponse) -> None:
    w.name(m.name)
    w.u32(m.epoch)
    w.fixed(m.nonce, NONCE)
    w.flag(m.granted)
    w.fixed(m.eph_pub, KEY)
    w.fixed(m.aead_nonce, AEAD_NONCE)
    w.blob(m.ciphertext)


def r_resp(r: Reader, trailer: bytes) -> RenewalResponse:
    return RenewalResponse(
        r.name(),
        r.u32(),
        r.fixed(NONCE),
        r.flag(),
        r.fixed(KEY),
        r.fixed(AEAD_NONCE),
        r.blob(),
        trailer,
    )


def w_bundle(w: Writer, m: TokenBundle) -> None:
    w_token(w, m.token)
    w.count(len(m.epoch_keys))
    for k in m.epoch_keys:
        w_epoch_key(w, k)
    w.fixed(m.rsu_kx_pub, KEY)


def r_bundle(r: Reader, trailer: bytes) -> TokenBundle:
    token = r_token(r)
    keys = tuple(r_epoch_key(r) for _ in range(r.count()))
    return TokenBundle(token, keys, r.fixed(KEY))


def w_dist(w: Writer, m: RoundDistribution) -> None:
    w.name(m.stakeholder)
    w.u32(m.epoch)
    w.fixed(m.uuid_r, UUID)
    w.fixed(m.eph_pub, KEY)
    w.fixed(m.aead_nonce, AEAD_NONCE)
    w.blob(m.ciphertext)


def r_dist(r: Reader, trailer: bytes) -> RoundDistribution:
    return RoundDistribution(
        r.name(), r.u32(), r.fixed(UUID), r.fixed(KEY), r.fixed(AEAD_NONCE), r.blob(), trailer
    )


def w_payload(w: Writer, m: DistributionPayload) -> None:
    w.fixed(m.share, CHAL_BYTES)
    w.fixed(m.enroll_key, KEY)
    w.fixed(m.round_pub, KEY)
    w.fixed(m.attestation, SIG)


def r_payload(r: Reader, trailer: bytes) -> DistributionPayload:
    return DistributionPayload(*r.unpack(_PAYLOAD))
