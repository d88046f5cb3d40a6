"""The RSU and the participant's side of token renewal (paper Algorithm 1, lines 7-15).

The RSU receives each epoch's Sig_r shares securely from both stakeholders, derives the round
key, verifies renewal requests (signature, nonce, Chal_c and a proof of Resp_c recomputed from
the stakeholders' enrollment keys, identity registry against Sybils) and answers with round
tokens encrypted to the requester's X25519 key.
"""

from __future__ import annotations

import hashlib
import hmac
import math
from dataclasses import dataclass, field

import numpy as np
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey

from conclave_env.protocol.credentials import (
    GOV,
    MNF,
    Credential,
    attestation_digest,
    compose,
    enrollment_share,
    round_private_key,
)
from conclave_env.protocol.crypto import (
    KeyHolder,
    Verifier,
    ed_pub,
    open_from,
    seal_to,
    sign,
    x_pub,
)
from conclave_env.protocol.wire import (
    DistributionPayload,
    EpochKey,
    ProtocolError,
    RenewalRequest,
    RenewalResponse,
    RoundDistribution,
    RoundToken,
    TokenBundle,
    decode,
    encode,
    frame_digest,
    seal,
    token_digest,
)


def epoch_key_ok(k: EpochKey, stakeholder_pubs: dict[str, bytes], verifier: Verifier) -> bool:
    """Both stakeholders attested this round public key."""
    d = attestation_digest(k.epoch, k.uuid_r, k.round_pub)
    return verifier.verify(stakeholder_pubs[MNF], b"attest", d, k.att_mnf) and verifier.verify(
        stakeholder_pubs[GOV], b"attest", d, k.att_gov
    )


def proof_digest(req: RenewalRequest) -> bytes:
    """The request digest that the Resp_c proof covers (the proof field zeroed)."""
    from dataclasses import replace

    return frame_digest(encode(replace(req, proof=bytes(32), signature=bytes(64))))


class RoadsideUnit(KeyHolder):
    """The RSU at the intersection: issues round tokens, stores results."""

    name = "rsu_0"
    _KEYS = ("kx_key",)
    _KEY_MAPS = ("round_keys", "_pending_keys")
    _SHALLOW = ("_expected_memo",)  # a pure function of its keys (``_expected``)

    def __init__(
        self, stakeholder_pubs: dict[str, bytes], rng: np.random.Generator, verifier: Verifier
    ) -> None:
        self.kx_key = X25519PrivateKey.from_private_bytes(rng.bytes(32))
        self.kx_pub = x_pub(self.kx_key)
        self.stakeholder_pubs = stakeholder_pubs
        self.verifier = verifier
        self.round_keys: dict[int, Ed25519PrivateKey] = {}
        self.epoch_keys: dict[int, EpochKey] = {}
        self._pending: dict[int, dict[str, tuple[bytes, DistributionPayload]]] = {}
        self._pending_keys: dict[int, Ed25519PrivateKey] = {}  # derived, awaiting attestation
        self._pending_uuid: dict[int, bytes] = {}
        self._attestations: dict[int, dict[str, bytes]] = {}
        self.enroll_keys: dict[str, bytes] = {}
        #: identity and enrollment keys -> (Chal_c, Resp_c) (``_expected``)
        self._expected_memo: dict[tuple, tuple[bytes, bytes]] = {}
        self.registry: dict[bytes, str] = {}  # uuid -> name: one identity per enrollment
        self.names: dict[str, bytes] = {}  # name -> uuid
        self.kx_pubs: dict[str, bytes] = {}
        self._nonces: set[bytes] = set()
        self.revoked: dict[str, float] = {}  # name -> the time its revocation ends

    # --- round distribution ------------------------------------------------------------
    def receive_distribution(self, data: bytes) -> bool:
        """Verify, decrypt and store one stakeholder's part; derive the round key when whole."""
        try:
            msg = decode(data)
        except ProtocolError:
            return False
        if not isinstance(msg, RoundDistribution) or msg.stakeholder not in self.stakeholder_pubs:
            return False
        if not self.verifier.verify(
            self.stakeholder_pubs[msg.stakeholder], b"dist", frame_digest(data), msg.signature
        ):
            return False
        info = b"dist/" + msg.stakeholder.encode() + msg.epoch.to_bytes(4, "little")
        plain = open_from(self.kx_key, msg.eph_pub, msg.aead_nonce, msg.ciphertext, info)
        if plain is None:
            return False
        try:
            payload = decode(plain)
        except ProtocolError:
            return False
        if not isinstance(payload, DistributionPayload):
            return False
        if payload.attestation == bytes(len(payload.attestation)):  # step 1: a share of Sig_r
            parts = self._pending.setdefault(msg.epoch, {})
            parts[msg.stakeholder] = (msg.uuid_r, payload)
            if len(parts) == 2:
                (u1, p1), (u2, p2) = parts[MNF], parts[GOV]
                if u1 != u2:
                    return False
                shares = [np.frombuffer(p.share, dtype="<u2") for p in (p1, p2)]
                self._pending_keys[msg.epoch] = round_private_key(
                    compose(shares).to_bytes(), msg.epoch
                )
                self._pending_uuid[msg.epoch] = u1
                self.enroll_keys = {MNF: p1.enroll_key, GOV: p2.enroll_key}
                del self._pending[msg.epoch]
            return True
        # step 2: the stakeholder's attestation of the round public key the RSU showed it
        key = self._pending_keys.get(msg.epoch)
        if key is None or self._pending_uuid[msg.epoch] != msg.uuid_r:
            return False
        d = attestation_digest(msg.epoch, msg.uuid_r, payload.round_pub)
        if payload.round_pub != ed_pub(key) or not self.verifier.verify(
            self.stakeholder_pubs[msg.stakeholder], b"attest", d, payload.attestation
        ):
            return False
        atts = self._attestations.setdefault(msg.epoch, {})
        atts[msg.stakeholder] = payload.attestation
        if len(atts) == 2:
            self.round_keys[msg.epoch] = key
            self.epoch_keys[msg.epoch] = EpochKey(
                msg.epoch, msg.uuid_r, payload.round_pub, atts[MNF], atts[GOV]
            )
            del self._attestations[msg.epoch], self._pending_keys[msg.epoch]
        return True

    def round_pub_pending(self, epoch: int) -> bytes | None:
        """The public round key derived from Sig_r of ``epoch``, shown to the stakeholders for
        their attestations (None until both shares arrived)."""
        key = self._pending_keys.get(epoch)
        return None if key is None else ed_pub(key)

    # --- renewal -------------------------------------------------------------------------
    def credential_ok(self, req: RenewalRequest) -> bool:
        """Recompute Chal_c and Resp_c from both stakeholders' enrollment keys and compare."""
        if len(self.enroll_keys) != 2:
            return False
        c = req.credential
        chal, resp_c = self._expected(c.uuid, c.sign_pub, c.kx_pub)
        if not hmac.compare_digest(chal, c.chal):
            return False
        expect = hmac.digest(resp_c, proof_digest(req), "sha256")
        return hmac.compare_digest(expect, req.proof)

    def _expected(self, uuid: bytes, sign_pub: bytes, kx_pub: bytes) -> tuple[bytes, bytes]:
        """(Chal_c, Resp_c) of an identity under the current enrollment keys: a pure function
        of them (four LtHash expansions), kept per identity; a renewal still compares both."""
        key = (self.enroll_keys[MNF], self.enroll_keys[GOV], uuid, sign_pub, kx_pub)
        memo = self._expected_memo
        hit = memo.get(key)
        if hit is None:
            shares = {
                kind: compose(
                    [
                        enrollment_share(s, self.enroll_keys[s], kind, uuid, sign_pub, kx_pub)
                        for s in (MNF, GOV)
                    ]
                ).to_bytes()
                for kind in (b"chal", b"resp")
            }
            resp_c = hashlib.sha256(b"conclave/v1/resp" + shares[b"resp"]).digest()
            if len(memo) >= 4096:
                memo.clear()
            hit = memo[key] = (shares[b"chal"], resp_c)
        return hit

    def handle_renewal(
        self, data: bytes, time: float, epoch: int, rng: np.random.Generator
    ) -> bytes | None:
        """Answer a renewal request (granted or denied); None when no round key exists."""
        key = self.round_keys.get(epoch)
        if key is None:
            return None
        try:
            req = decode(data)
        except ProtocolError:
            return None
        if not isinstance(req, RenewalRequest):
            return None
        c = req.credential
        granted = (
            self.verifier.verify(c.sign_pub, b"renew-req", frame_digest(data), req.signature)
            and req.nonce not in self._nonces
            and req.epoch == epoch
            and abs(req.time - time) <= 1.0
            and self.registry.get(c.uuid, req.name) == req.name
            and self.names.get(req.name, c.uuid) == c.uuid
            and self.revoked.get(req.name, -math.inf) <= time
            and self.credential_ok(req)
        )
        self._nonces.add(req.nonce)
        ct, eph_pub, nonce = b"", bytes(32), bytes(12)
        if granted:
            self.registry[c.uuid] = req.name
            self.names[req.name] = c.uuid
            self.kx_pubs[req.name] = c.kx_pub
            tok = RoundToken(
                req.name,
                epoch,
                c.uuid,
                c.sign_pub,
                c.kx_pub,
                hashlib.sha256(c.chal).digest(),
                time,
                bytes(64),
            )
            tok = RoundToken(
                **{**tok.__dict__, "signature": sign(key, b"token", token_digest(tok))}
            )
            keys = tuple(
                self.epoch_keys[e] for e in (epoch - 1, epoch, epoch + 1) if e in self.epoch_keys
            )
            bundle = encode(TokenBundle(tok, keys, self.kx_pub))
            nonce = rng.bytes(12)
            eph_pub, ct = seal_to(c.kx_pub, bundle, _resp_info(req), rng.bytes(32), nonce)
        resp = RenewalResponse(req.name, epoch, req.nonce, granted, eph_pub, nonce, ct, bytes(64))
        out, _ = seal(resp, lambda d: sign(key, b"renew-resp", d))
        return out


def _resp_info(req: RenewalRequest) -> bytes:
    return b"renew/" + req.name.encode() + req.nonce


@dataclass
class Member(KeyHolder):
    """A participant's own keys, credential and tokens (what it stores locally)."""

    _KEYS = ("sign_key", "kx_key")

    name: str
    sign_key: Ed25519PrivateKey
    kx_key: X25519PrivateKey
    credential: Credential
    token: RoundToken | None = None
    archive: dict[int, RoundToken] = field(default_factory=dict)
    round_pubs: dict[int, bytes] = field(default_factory=dict)  # Resp_t: attested epoch keys
    rsu_kx_pub: bytes | None = None

    @property
    def sign_pub(self) -> bytes:
        return ed_pub(self.sign_key)

    def renewal_request(
        self, credential: Credential, epoch: int, time: float, rng: np.random.Generator
    ) -> tuple[bytes, bytes]:
        """A signed request with a fresh nonce and a proof of Resp_c: (bytes, nonce)."""
        req = RenewalRequest(
            self.name, credential.public, epoch, rng.bytes(16), time, bytes(32), bytes(64)
        )
        proof = hmac.digest(credential.resp, proof_digest(req), "sha256")
        req = RenewalRequest(**{**req.__dict__, "proof": proof})
        data, _ = seal(req, lambda d: sign(self.sign_key, b"renew-req", d))
        return data, req.nonce

    def accept_response(
        self, data: bytes, nonce: bytes, stakeholder_pubs: dict[str, bytes], verifier: Verifier
    ) -> bool:
        """Decrypt and check a renewal response; store the token and the attested keys."""
        try:
            resp = decode(data)
        except ProtocolError:
            return False
        if not isinstance(resp, RenewalResponse) or not resp.granted or resp.nonce != nonce:
            return False
        plain = open_from(
            self.kx_key,
            resp.eph_pub,
            resp.aead_nonce,
            resp.ciphertext,
            b"renew/" + self.name.encode() + nonce,
        )
        if plain is None:
            return False
        try:
            bundle = decode(plain)
        except ProtocolError:
            return False
        if not isinstance(bundle, TokenBundle):
            return False
        keys = {
            k.epoch: k for k in bundle.epoch_keys if epoch_key_ok(k, stakeholder_pubs, verifier)
        }
        ek = keys.get(resp.epoch)
        tok = bundle.token
        if ek is None or tok.epoch != resp.epoch or tok.name != self.name:
            return False
        if not verifier.verify(ek.round_pub, b"renew-resp", frame_digest(data), resp.signature):
            return False
        if not verifier.verify(ek.round_pub, b"token", token_digest(tok), tok.signature):
            return False
        self.round_pubs.update({e: k.round_pub for e, k in keys.items()})
        self.token = tok
        self.archive[tok.epoch] = tok
        self.rsu_kx_pub = bundle.rsu_kx_pub
        return True
