"""Three-party authentication: every forged, stolen, stale or tampered credential is rejected."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace

import numpy as np
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from hypothesis import given, settings
from hypothesis import strategies as st

from conclave_env.errors import ConfigError
from conclave_env.protocol import ConclaveProtocol, TransmitHooks, decode, lthash
from conclave_env.protocol.credentials import Stakeholder, issue_epoch
from conclave_env.protocol.crypto import open_from
from conclave_env.protocol.wire import ProtocolError, RoundToken, SensingMessage, frame_digest
from conclave_env.stages import Fault, Stage
from tests.protocol.conftest import Scenario, roster


def accepted(sc: Scenario, pkt: bytes, link: str, rnd: int, observer: str = "cav_0") -> bool:
    """Would ``observer`` accept this sensing frame arriving on the link from ``link``?"""
    try:
        msg = decode(pkt)
    except ProtocolError:
        return False
    if not isinstance(msg, SensingMessage):
        return False
    p = sc.proto
    return (
        p.checker.check(
            msg, frame_digest(pkt), link, rnd, p.epoch(float(rnd)), p.members[observer].round_pubs
        )
        is None
    )


def sensing_frames(sc: Scenario, rnd: int) -> dict[str, bytes]:
    return {s: d for r, s, q, d in sc.proto.last_transcript if d[3] == 1 and s != "rsu_0"}


@pytest.mark.parametrize("with_mnf,with_gov", [(True, False), (False, True), (False, False)])
def test_credential_minted_without_a_stakeholder_is_rejected(with_mnf, with_gov):
    sc = Scenario(revocation="none")  # the check itself, every round
    m = sc.proto.members["cav_2"]
    forged = sc.proto.minter.mint(m.credential.public, with_mnf=with_mnf, with_gov=with_gov)
    assert forged.public.chal != m.credential.public.chal
    data, _ = m.renewal_request(forged, sc.proto.epoch(0.0), 0.0, np.random.default_rng(5))
    req = decode(data)
    assert not sc.proto.rsu.credential_ok(req)
    genuine, _ = m.renewal_request(m.credential, sc.proto.epoch(0.0), 0.0, np.random.default_rng(6))
    assert sc.proto.rsu.credential_ok(decode(genuine))

    @dataclass
    class Forge(Fault, TransmitHooks):
        stage = Stage.TRANSMIT

        def tamper_credential(self, agent, credential, minter):
            return forged

    for r in range(3):
        out = sc.step(r, (Forge("x", ("cav_2",), 0.0, 0.0),))
        assert out.rejected == {"cav_2": "invalid-credential"}


def test_lthash_is_homomorphic_and_domain_bound():
    a, b = lthash.element(b"x", b"1"), lthash.element(b"x", b"2")
    h1 = lthash.LtHash().add(a).add(b)
    h2 = lthash.LtHash().add(b).add(a)
    assert h1 == h2 and h1.to_bytes() == h2.to_bytes()
    assert h1.remove(b) == lthash.LtHash().add(a)
    assert not np.array_equal(lthash.element(b"x", b"1"), lthash.element(b"y", b"1"))
    assert lthash.element(b"x", b"1").dtype == np.uint16
    assert len(lthash.LtHash().add(a).to_bytes()) == 2048


def test_stakeholder_withdrawal_means_no_round_key():
    sc = Scenario()
    sc.proto.gov.withdrawn = True
    assert issue_epoch(sc.proto.mnf, sc.proto.gov, 99, sc.proto.rsu, np.random.default_rng(0)) == []
    # without new epochs, tokens age out: nobody is accepted once the slack epoch is over
    out = sc.proto.run_round(200, 200.0, {})
    assert out.n == 0
    assert 99 not in sc.proto.rsu.round_keys


def test_eavesdropper_cannot_open_renewal_response():
    sc = Scenario()
    resp = next(d for r, s, q, d in sc.proto.setup_transcript if d[3] == 7)
    msg = decode(resp)
    other = sc.proto.members["cav_3"] if msg.name != "cav_3" else sc.proto.members["cav_0"]
    info = b"renew/" + msg.name.encode() + msg.nonce
    assert open_from(other.kx_key, msg.eph_pub, msg.aead_nonce, msg.ciphertext, info) is None
    owner = sc.proto.members[msg.name]
    assert open_from(owner.kx_key, msg.eph_pub, msg.aead_nonce, msg.ciphertext, info)


def test_renewal_request_replay_is_denied():
    sc = Scenario()
    req = next(d for r, s, q, d in sc.proto.setup_transcript if d[3] == 6)
    e = decode(req).epoch
    when = decode(req).time
    resp = decode(sc.proto.rsu.handle_renewal(req, when, e, np.random.default_rng(0)))
    assert not resp.granted


def _swap(sc: Scenario, rnd: int, fn) -> bytes:
    sc.step(rnd)
    return fn(sensing_frames(sc, rnd))


def test_another_participants_token_is_rejected():
    sc = Scenario()
    sc.step(0)
    frames = sensing_frames(sc, 0)
    mine, theirs = decode(frames["cav_1"]), decode(frames["cav_2"])
    stolen = replace(mine, token=theirs.token)
    pkt = sc.proto.members and _resign(sc, "cav_1", stolen)
    assert accepted(sc, frames["cav_1"], "cav_1", 0)
    assert not accepted(sc, pkt, "cav_1", 0)
    # the thief also takes the victim's credential: the signature no longer matches the token
    pkt2 = _resign(sc, "cav_1", replace(stolen, credential=theirs.credential))
    assert not accepted(sc, pkt2, "cav_1", 0)


def _resign(sc: Scenario, signer: str, msg) -> bytes:
    from conclave_env.protocol.crypto import sign
    from conclave_env.protocol.wire import seal

    key = sc.proto.members[signer].sign_key
    return seal(msg, lambda d: sign(key, b"sensing", d))[0]


def test_wrong_key_is_rejected():
    sc = Scenario()
    sc.step(0)
    frames = sensing_frames(sc, 0)
    msg = decode(frames["cav_1"])
    assert not accepted(sc, _resign(sc, "cav_3", msg), "cav_1", 0)


def test_expired_token_rejected_previous_epoch_accepted():
    sc = Scenario()
    sc.step(0)
    m = sc.proto.members["cav_1"]
    msg = decode(sensing_frames(sc, 0)["cav_1"])
    cur = sc.proto.epoch(0.0)
    prev = replace(msg, token=m.archive[cur - 1])
    old = replace(msg, token=m.archive[cur - 2])
    assert accepted(sc, _resign(sc, "cav_1", prev), "cav_1", 0)
    assert not accepted(sc, _resign(sc, "cav_1", old), "cav_1", 0)
    assert (
        sc.proto.checker.check(
            decode(_resign(sc, "cav_1", old)),
            frame_digest(_resign(sc, "cav_1", old)),
            "cav_1",
            0,
            cur,
            m.round_pubs,
        )
        == "expired-token"
    )


def test_replayed_and_reidentified_messages_rejected():
    sc = Scenario()
    sc.step(0)
    old = sensing_frames(sc, 0)
    sc.step(1)
    assert not accepted(sc, old["cav_2"], "cav_2", 1)  # replay of own earlier round
    assert not accepted(sc, old["cav_2"], "cav_1", 1)  # a peer's old message, other identity
    new = sensing_frames(sc, 1)
    assert not accepted(sc, new["cav_2"], "cav_1", 1)  # a peer's current message, re-sent
    mine = decode(new["cav_1"])
    rewrapped = replace(mine, report=decode(old["cav_2"]).report)
    assert not accepted(sc, _resign(sc, "cav_1", rewrapped), "cav_1", 1)


def test_sybil_duplicate_identity():
    proto = ConclaveProtocol()
    dup = roster(2, 1) + roster(1, 0)
    with pytest.raises(ConfigError) as exc:
        proto.reset(dup, np.random.default_rng(0))
    assert exc.value.field == "participants"
    sc = Scenario()
    m = sc.proto.members["cav_0"]
    sybil = replace(m, name="cav_9")  # same enrollment (UUID, keys), second name
    data, _ = sybil.renewal_request(
        m.credential, sc.proto.epoch(0.0), 0.0, np.random.default_rng(1)
    )
    resp = decode(
        sc.proto.rsu.handle_renewal(data, 0.0, sc.proto.epoch(0.0), np.random.default_rng(2))
    )
    assert not resp.granted


def test_stakeholder_secrets_are_not_exported():
    s = Stakeholder("gov", bytes(range(32)))
    assert all(bytes(range(32)) != v for v in vars(s).values() if isinstance(v, bytes))


_FLIP_SC = Scenario(seed=11)
_FLIP_SC.step(0)
_FLIP_SC.step(1)
_FRAMES = [(s, q, d) for r, s, q, d in _FLIP_SC.proto.last_transcript if r == 1]
_SENSING = next(d for s, q, d in _FRAMES if d[3] == 1)
_LINKS = [(s, q, d) for s, q, d in _FRAMES if d[3] in (2, 3) and q != "rsu_0"]


@settings(max_examples=400, deadline=None)
@given(st.integers(0, len(_SENSING) * 8 - 1))
def test_any_bit_flip_in_sensing_message_is_rejected(bit):
    sender = decode(_SENSING).sender
    assert accepted(_FLIP_SC, _SENSING, sender, 1)
    b = bytearray(_SENSING)
    b[bit // 8] ^= 1 << (bit % 8)
    assert not accepted(_FLIP_SC, bytes(b), sender, 1)


def link_accepted(pkt: bytes, sender: str, receiver: str) -> bool:
    from conclave_env.protocol.linkauth import link_frame
    from conclave_env.protocol.round import RoundState

    sc = _FLIP_SC
    state = RoundState(sc.proto, 1, 1.0, sc.proto.epoch(1.0), tuple(sc.names), {}, {}, None, [])
    kind = type(decode(_LINKS[0][2]))
    try:
        kind = type(decode(pkt))
    except ProtocolError:
        return False
    return link_frame(state, pkt, kind, sender, receiver, True) is not None


@settings(max_examples=600, deadline=None)
@given(st.integers(0, len(_LINKS) - 1), st.integers(0, 1 << 30))
def test_any_bit_flip_in_echo_or_vote_is_rejected(i, bit):
    s, q, d = _LINKS[i]
    assert link_accepted(d, s, q)
    b = bytearray(d)
    pos = bit % (len(d) * 8)
    b[pos // 8] ^= 1 << (pos % 8)
    assert not link_accepted(bytes(b), s, q)


@pytest.mark.parametrize("kind", [6, 7, 9])
def test_bit_flips_in_renewal_and_distribution_rejected(kind):
    """Each flipped copy is refused where the unmodified frame, checked on an identical copy of
    the receiver's state, is accepted (so the refusal comes from the flip, not from a nonce
    already used or a stale epoch)."""
    import copy

    sc = Scenario(seed=4)
    rng = np.random.default_rng(0)
    if kind == 6:
        m = sc.proto.members["cav_1"]
        t = 1.0
        d, _ = m.renewal_request(m.credential, sc.proto.epoch(t), t, rng)  # fresh nonce
    else:
        frames = [(s, q, d) for r, s, q, d in sc.proto.setup_transcript if d[3] == kind]
        # kind 9: the last epoch's first frame, a share (its attestations need the pair)
        _, q, d = frames[-1] if kind == 7 else frames[-4]

    def accepts(frame: bytes) -> bool:
        if kind == 6:
            rsu = copy.deepcopy(sc.proto.rsu)
            out = rsu.handle_renewal(frame, t, sc.proto.epoch(t), np.random.default_rng(1))
            if out is None:
                return False
            try:
                return decode(out).granted
            except ProtocolError:
                return False
        if kind == 7:
            member = copy.deepcopy(sc.proto.members[q])
            return member.accept_response(
                frame, decode(d).nonce, sc.proto.stakeholder_pubs, sc.proto.verifier
            )
        rsu = copy.deepcopy(sc.proto.rsu)
        rsu.round_keys.clear()
        rsu.epoch_keys.clear()
        return rsu.receive_distribution(frame)

    assert accepts(d)
    for bit in rng.choice(len(d) * 8, size=40, replace=False):
        b = bytearray(d)
        b[bit // 8] ^= 1 << (bit % 8)
        assert not accepts(bytes(b)), bit


IDENTITY = (1).to_bytes(32, "little")  # the Ed25519 identity point (order 1)


def test_small_order_and_invalid_keys_are_refused_at_enrollment():
    """With the identity as its key, signature (identity, 0) verified for any message."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

    from conclave_env.protocol.credentials import enroll
    from conclave_env.protocol.crypto import Verifier
    from conclave_env.protocol.keycheck import (
        ed25519_public_key_ok,
        ed25519_public_key_prime_order,
    )

    forged = IDENTITY + bytes(32)
    Ed25519PublicKey.from_public_bytes(IDENTITY).verify(forged, b"anything")  # the library: ok
    assert not Verifier().verify(IDENTITY, b"sensing", bytes(32), forged)
    sc = Scenario()
    m = sc.proto.members["cav_0"]
    good_kx = m.credential.public.kx_pub
    p = 2**255 - 19
    small = [IDENTITY, (p - 1).to_bytes(32, "little"), bytes(32)]  # orders 1, 2, 4
    for bad in [*small, (p + 1).to_bytes(32, "little"), b"\x02" * 32]:  # + non-canonical, off
        assert not ed25519_public_key_ok(bad)
        assert not ed25519_public_key_prime_order(bad)
        with pytest.raises(ConfigError) as exc:
            enroll(bytes(16), bad, good_kx, sc.proto.mnf, sc.proto.gov)
        assert exc.value.field == "sign_pub"
    with pytest.raises(ConfigError) as exc:
        enroll(bytes(16), m.credential.public.sign_pub, bytes(32), sc.proto.mnf, sc.proto.gov)
    assert exc.value.field == "kx_pub"
    assert enroll(bytes(16), m.credential.public.sign_pub, good_kx, sc.proto.mnf, sc.proto.gov)


def _presented(sc: Scenario, cred, token) -> bool:
    """Would cav_0 accept a sensing message from cav_2 presenting ``cred`` and ``token``?"""
    from conclave_env.protocol.crypto import sign
    from conclave_env.protocol.wire import seal

    m = sc.proto.members["cav_2"]
    rnd = 1
    rep = decode(sensing_frames(sc, 1)["cav_2"]).report
    msg = SensingMessage(rnd, "cav_2", cred, token, rep, bytes(64))
    data, _ = seal(msg, lambda d: sign(m.sign_key, b"sensing", d))
    return accepted(sc, data, "cav_2", rnd)


def _token_for(sc: Scenario, cred, round_key) -> RoundToken:
    from conclave_env.protocol.crypto import sign
    from conclave_env.protocol.rsu import token_digest

    tok = RoundToken(
        "cav_2",
        sc.proto.epoch(1.0),
        cred.uuid,
        cred.sign_pub,
        cred.kx_pub,
        hashlib.sha256(cred.chal).digest(),
        1.0,
        bytes(64),
    )
    return replace(tok, signature=sign(round_key, b"token", token_digest(tok)))


def test_no_single_stakeholder_authorizes():
    """A token for a credential one stakeholder never took part in is accepted by no peer,
    whichever single party (a stakeholder or the RSU) made it."""
    sc = Scenario()
    sc.step(0)
    sc.step(1)
    m = sc.proto.members["cav_2"]
    genuine = m.credential.public
    rsu_key = sc.proto.rsu.round_keys[sc.proto.epoch(1.0)]
    assert _presented(sc, genuine, _token_for(sc, genuine, rsu_key))  # the control
    # (a) the RSU alone (or any holder of the round key): a credential without the
    # Government's part, with a token signed by the genuine round key
    without_gov = sc.proto.minter.mint(genuine, with_mnf=True, with_gov=False).public
    assert not _presented(sc, without_gov, _token_for(sc, without_gov, rsu_key))
    # ... or with the Government's certificate replaced by the Manufacturer's own signature
    own = replace(without_gov, cert_gov=without_gov.cert_mnf)
    assert not _presented(sc, own, _token_for(sc, own, rsu_key))
    # (b) the Manufacturer alone: it can certify and attest only its own part. What it sees of
    # the round key's issuance is its own share and the public key: no private round key.
    mnf_frames = [d for r, s_, q, d in sc.proto.setup_transcript if s_ == "mnf"]
    assert mnf_frames and all(
        q == "rsu_0" for r, s_, q, d in sc.proto.setup_transcript if s_ == "mnf"
    )
    from conclave_env.protocol.credentials import compose, round_private_key

    e = sc.proto.epoch(1.0)
    uuid_r = sc.proto.rsu.epoch_keys[e].uuid_r
    guess = round_private_key(compose([sc.proto.mnf.round_share(e, uuid_r)]).to_bytes(), e)
    assert not _presented(sc, genuine, _token_for(sc, genuine, guess))
    # a round key it made up and attested itself is not attested by the Government
    from conclave_env.protocol.rsu import epoch_key_ok
    from conclave_env.protocol.wire import EpochKey

    fake = Ed25519PrivateKey.from_private_bytes(bytes(range(32)))
    pub = fake.public_key().public_bytes_raw()
    att = sc.proto.mnf.attest(e, uuid_r, pub)
    assert not epoch_key_ok(
        EpochKey(e, uuid_r, pub, att, att), sc.proto.stakeholder_pubs, sc.proto.verifier
    )


# an Ed25519 point of order 8 (a torsion point: [8]T = O, [4]T != O; checked below)
ORDER_8 = bytes.fromhex("c7176a703d4dd84fba3c0b760d10670f2a2053fa2c39ccc64ec7fd7792ac037a")


def _encode(pt) -> bytes:
    from conclave_env.protocol.keycheck import _P

    x, y, z, _ = pt
    zi = pow(z, _P - 2, _P)
    x, y = x * zi % _P, y * zi % _P
    return (y | (x & 1) << 255).to_bytes(32, "little")


def test_mixed_order_keys_are_refused_at_enrollment():
    """A valid key plus a torsion point passes the cheap small-order check but is not in the
    prime-order subgroup: enrollment refuses it; the valid key itself is accepted."""
    from conclave_env.protocol import keycheck as kc
    from conclave_env.protocol.credentials import enroll

    tx, ty = kc._decode_point(ORDER_8)
    torsion = (tx, ty, 1, tx * ty % kc._P)
    t4 = kc._double(kc._double(torsion))
    assert _encode(t4) != IDENTITY and _encode(kc._double(t4)) == IDENTITY  # order 8
    sc = Scenario()
    m = sc.proto.members["cav_0"]
    good = m.credential.public.sign_pub
    ax, ay = kc._decode_point(good)
    mixed = _encode(kc._add((ax, ay, 1, ax * ay % kc._P), torsion))
    assert mixed != good
    assert kc.ed25519_public_key_ok(mixed)  # not of small order: the cheap check passes
    assert not kc.ed25519_public_key_prime_order(mixed)
    assert not kc.ed25519_public_key_prime_order(ORDER_8)  # the torsion point itself
    assert kc.ed25519_public_key_prime_order(good)
    assert _encode(kc._times_l(ax, ay)) == IDENTITY
    kx = m.credential.public.kx_pub
    with pytest.raises(ConfigError) as exc:
        enroll(bytes(16), mixed, kx, sc.proto.mnf, sc.proto.gov)
    assert exc.value.field == "sign_pub"
    assert enroll(bytes(16), good, kx, sc.proto.mnf, sc.proto.gov)


@pytest.mark.parametrize("kind", [bytearray, list])
def test_enrollment_refuses_a_key_that_is_not_bytes_with_a_typed_error(kind):
    """The prime-order check's cache is keyed by the key bytes: a bytearray or list key is
    unhashable and must be refused as ``ConfigError("sign_pub")``, not a TypeError."""
    from conclave_env.protocol.credentials import enroll

    sc = Scenario()
    pub = sc.proto.members["cav_0"].credential.public
    with pytest.raises(ConfigError) as exc:
        enroll(bytes(16), kind(pub.sign_pub), pub.kx_pub, sc.proto.mnf, sc.proto.gov)
    assert exc.value.field == "sign_pub"


_HOSTILE_TOKENS = {
    # fields no frame can encode: the insider's message never leaves it
    "nan issued_at": lambda t: replace(t, issued_at=float("nan")),
    "epoch out of range": lambda t: replace(t, epoch=2**70),
    "negative epoch": lambda t: replace(t, epoch=-1),
    "bool epoch": lambda t: replace(t, epoch=True),
    "short uuid": lambda t: replace(t, uuid=b"\x01\x02"),
    "not a token": lambda t: object(),
    # encodable, but mutable or odd types: the wire carries bytes, receivers parse bytes
    "bytearray kx_pub": lambda t: replace(t, kx_pub=bytearray(t.kx_pub)),
    "bytearray signature": lambda t: replace(t, signature=bytearray(t.signature)),
    "numpy epoch": lambda t: replace(t, epoch=np.int64(t.epoch)),
}


@pytest.mark.parametrize("kind", sorted(_HOSTILE_TOKENS))
def test_an_insiders_hostile_token_never_raises_and_never_reaches_a_receiver(kind):
    """A participant's own hooks (an insider holding its keys) hand the sensing phase tokens no
    frame can carry, or odd types that encode: the round neither raises nor lets the hook's
    objects in. What cannot be encoded is not sent (the sender is missing: rejected); what
    encodes is what the wire carries, and receivers hold only parsed bytes."""
    sc = Scenario(revocation="none")
    tamper = _HOSTILE_TOKENS[kind]

    @dataclass
    class Hostile(Fault, TransmitHooks):
        stage = Stage.TRANSMIT

        def tamper_token(self, agent, token, archive):
            return tamper(token)

    honest_bytes = kind.startswith(("bytearray", "numpy"))
    for r in range(3):
        out = sc.step(r, (Hostile("x", ("cav_2",), 0.0, 0.0),))
        if honest_bytes:  # the same bytes as the honest token: accepted
            assert "cav_2" not in out.rejected
        else:
            assert "cav_2" in out.rejected
        for tokens in sc.proto.peer_tokens.values():
            tok = tokens.get("cav_2")
            if tok is not None:  # what a receiver keeps is the parse of the frame
                assert type(tok) is RoundToken and type(tok.epoch) is int
                assert all(type(v) is bytes for v in (tok.kx_pub, tok.signature, tok.uuid))


def test_an_insider_whose_hook_drops_its_credential_is_missing_not_a_crash():
    sc = Scenario(revocation="none")

    @dataclass
    class NoCredential(Fault, TransmitHooks):
        stage = Stage.TRANSMIT

        def tamper_credential(self, agent, credential, minter):
            return None

    for r in range(2):
        out = sc.step(r, (NoCredential("x", ("cav_2",), 0.0, 0.0),))
        assert "cav_2" in out.rejected and len(out.rejected) == 1
