"""Three-party enrollment (Chal_c / Resp_c) and round signatures (Sig_r), paper Algorithm 1.

Government and Manufacturer each hold a secret. From it each derives (one-way, HMAC) an
enrollment key, a round key and an Ed25519 attestation key; the secret itself never leaves the
stakeholder. Enrollment: each stakeholder computes its LtHash share of the participant's
challenge and response from its enrollment key and the participant's UUID and public keys; the
shares are added (LtHash is homomorphic, so the order of the interactive process does not
matter and neither party learns the other's key). Chal_c = the sum of challenge shares;
Resp_c = SHA-256 of the sum of response shares (kept secret by the participant). Sig_r of an
epoch = the sum of both stakeholders' round shares; the epoch's Ed25519 round key is derived
from it, so without both stakeholders there is no round key and no token.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from conclave_env.errors import ConfigError
from conclave_env.protocol import lthash
from conclave_env.protocol.crypto import KeyHolder, ed_pub, hkdf, prf, seal_to, sign
from conclave_env.protocol.keycheck import ed25519_public_key_prime_order, x25519_public_key_ok
from conclave_env.protocol.wire import (
    DistributionPayload,
    FrozenValue,
    PublicCredential,
    RoundDistribution,
    encode,
    seal,
)

MNF = "mnf"
GOV = "gov"


class Stakeholder(KeyHolder):
    """Manufacturer or Government: holds a secret, contributes shares, attests round keys."""

    _KEYS = ("_sign_key",)

    def __init__(self, name: str, secret: bytes) -> None:
        if len(secret) != 32:
            raise ValueError("stakeholder secret must be 32 bytes")
        self.name = name
        self.enroll_key = prf(secret, b"enroll-key")
        self._round_key = prf(secret, b"round-key")
        self._sign_key = Ed25519PrivateKey.from_private_bytes(prf(secret, b"attest-key"))
        self.public_key = ed_pub(self._sign_key)
        self.withdrawn = False

    def chal_share(self, uuid: bytes, sign_pub: bytes, kx_pub: bytes) -> np.ndarray:
        return enrollment_share(self.name, self.enroll_key, b"chal", uuid, sign_pub, kx_pub)

    def resp_share(self, uuid: bytes, sign_pub: bytes, kx_pub: bytes) -> np.ndarray:
        return enrollment_share(self.name, self.enroll_key, b"resp", uuid, sign_pub, kx_pub)

    def round_share(self, epoch: int, uuid_r: bytes) -> np.ndarray:
        return lthash.element(
            b"round/" + self.name.encode(),
            prf(self._round_key, epoch.to_bytes(4, "little"), uuid_r),
        )

    def attest(self, epoch: int, uuid_r: bytes, round_pub: bytes) -> bytes:
        return sign(self._sign_key, b"attest", attestation_digest(epoch, uuid_r, round_pub))

    def certify(self, uuid: bytes, sign_pub: bytes, kx_pub: bytes, chal: bytes) -> bytes:
        """This stakeholder's signature on an identity it enrolled (its part of the credential)."""
        return sign(self._sign_key, b"cert", credential_digest(uuid, sign_pub, kx_pub, chal))

    def sign_digest(self, domain: bytes, digest: bytes) -> bytes:
        return sign(self._sign_key, domain, digest)


def enrollment_share(
    owner: str, enroll_key: bytes, kind: bytes, uuid: bytes, sign_pub: bytes, kx_pub: bytes
) -> np.ndarray:
    """One stakeholder's LtHash share, bound to its name, the share kind and the identity."""
    return lthash.element(
        kind + b"/" + owner.encode(), prf(enroll_key, kind, uuid, sign_pub, kx_pub)
    )


def credential_digest(uuid: bytes, sign_pub: bytes, kx_pub: bytes, chal: bytes) -> bytes:
    """What each stakeholder's certificate signs: the identity and SHA-256(Chal_c)."""
    return hashlib.sha256(
        b"conclave/v1/cert" + uuid + sign_pub + kx_pub + hashlib.sha256(chal).digest()
    ).digest()


def attestation_digest(epoch: int, uuid_r: bytes, round_pub: bytes) -> bytes:
    return hashlib.sha256(epoch.to_bytes(4, "little") + uuid_r + round_pub).digest()


@dataclass(frozen=True)
class Credential(FrozenValue):
    """A participant's enrollment: the public part it shows, and Resp_c which it keeps."""

    public: PublicCredential
    resp: bytes


def compose(shares: list[np.ndarray]) -> lthash.LtHash:
    h = lthash.LtHash()
    for s in shares:
        h.add(s)
    return h


def enroll(
    uuid: bytes, sign_pub: bytes, kx_pub: bytes, mnf: Stakeholder, gov: Stakeholder
) -> Credential:
    """The interactive enrollment: each stakeholder adds its own shares; secrets stay put.

    Keys that are not valid points, or of small order, are refused (ConfigError): with a
    small-order Ed25519 key a forged signature verifies for any message. An Ed25519 key must
    be of prime order (no torsion component: mixed-order keys are refused too)."""
    if not ed25519_public_key_prime_order(sign_pub):
        raise ConfigError("sign_pub", "not a valid Ed25519 public key of prime order")
    if not x25519_public_key_ok(kx_pub):
        raise ConfigError("kx_pub", "not a valid X25519 public key of large order")
    chal = compose([mnf.chal_share(uuid, sign_pub, kx_pub), gov.chal_share(uuid, sign_pub, kx_pub)])
    resp = compose([mnf.resp_share(uuid, sign_pub, kx_pub), gov.resp_share(uuid, sign_pub, kx_pub)])
    c = chal.to_bytes()
    return Credential(
        PublicCredential(
            uuid,
            sign_pub,
            kx_pub,
            c,
            mnf.certify(uuid, sign_pub, kx_pub, c),
            gov.certify(uuid, sign_pub, kx_pub, c),
        ),
        hashlib.sha256(b"conclave/v1/resp" + resp.to_bytes()).digest(),
    )


class Minter:
    """Mints credentials with or without each real stakeholder (E10 and tests).

    A stakeholder left out is replaced by an impostor with a secret derived from public data:
    the result is a well-formed credential that verification must reject.
    """

    def __init__(self, mnf: Stakeholder, gov: Stakeholder) -> None:
        self._mnf, self._gov = mnf, gov

    def mint(
        self, public: PublicCredential, *, with_mnf: bool, with_gov: bool
    ) -> Credential | None:
        """A credential for ``public``'s identity; None when no enrollment accepts it (keys
        that are not valid prime-order points or not bytes, a UUID that is not bytes): a
        hook minting from such input gets no credential, and so sends nothing."""
        try:
            seed = hashlib.sha256(b"impostor" + public.uuid).digest()
            mnf = self._mnf if with_mnf else Stakeholder(MNF, hkdf(seed, b"mnf"))
            gov = self._gov if with_gov else Stakeholder(GOV, hkdf(seed, b"gov"))
            return enroll(public.uuid, public.sign_pub, public.kx_pub, mnf, gov)
        except (ConfigError, TypeError, ValueError, AttributeError, OverflowError):
            return None


def round_private_key(sig_r: bytes, epoch: int) -> Ed25519PrivateKey:
    """The epoch's round signing key, derived from Sig_r (needs both stakeholders' shares)."""
    return Ed25519PrivateKey.from_private_bytes(
        hkdf(sig_r, b"conclave/v1/round-key/" + epoch.to_bytes(4, "little"))
    )


def issue_epoch(
    mnf: Stakeholder, gov: Stakeholder, epoch: int, rsu, rng: np.random.Generator
) -> list[tuple[str, bytes]]:
    """Both stakeholders give the RSU what it needs for ``epoch``'s round key; returns the
    frames sent (each already delivered to ``rsu``, a ``RoadsideUnit``).

    1. Each stakeholder sends the RSU its LtHash share of Sig_r, encrypted to the RSU alone
       (the stakeholders do not swap shares: neither one holds Sig_r, so neither can derive
       the round key and sign tokens).
    2. The RSU composes Sig_r, derives the round key and shows each stakeholder its public
       key; each attests it with its own Ed25519 key. Peers accept a round key only with both
       attestations, and a credential only with both certificates.
    A withdrawn stakeholder takes no part: no Sig_r, no round key for that epoch.
    """
    uuid_r = rng.bytes(16)
    if mnf.withdrawn or gov.withdrawn:
        return []
    out = []
    for s in (mnf, gov):
        share = s.round_share(epoch, uuid_r).astype("<u2").tobytes()
        payload = DistributionPayload(share, s.enroll_key, bytes(32), bytes(64))
        out.append((s.name, _distribution(s, epoch, uuid_r, payload, rsu.kx_pub, rng)))
        rsu.receive_distribution(out[-1][1])
    round_pub = rsu.round_pub_pending(epoch)
    if round_pub is None:
        return out
    for s in (mnf, gov):
        payload = DistributionPayload(
            bytes(len(share)), s.enroll_key, round_pub, s.attest(epoch, uuid_r, round_pub)
        )
        out.append((s.name, _distribution(s, epoch, uuid_r, payload, rsu.kx_pub, rng)))
        rsu.receive_distribution(out[-1][1])
    return out


def _distribution(
    s: Stakeholder,
    epoch: int,
    uuid_r: bytes,
    payload: DistributionPayload,
    rsu_kx_pub: bytes,
    rng: np.random.Generator,
) -> bytes:
    """A RoundDistribution: ``payload`` encrypted to the RSU, signed by the stakeholder."""
    info = b"dist/" + s.name.encode() + epoch.to_bytes(4, "little")
    nonce = rng.bytes(12)
    eph_pub, ct = seal_to(rsu_kx_pub, encode(payload), info, rng.bytes(32), nonce)
    msg = RoundDistribution(s.name, epoch, uuid_r, eph_pub, nonce, ct, bytes(64))
    data, _ = seal(msg, lambda d: s.sign_digest(b"dist", d))
    return data
