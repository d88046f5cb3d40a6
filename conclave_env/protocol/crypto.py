"""Thin, cached wrappers over ``cryptography``: Ed25519, X25519 + HKDF + ChaCha20-Poly1305, HMAC.

Nothing here is hand-rolled cryptography; the wrappers fix domain separation and cache the
results of pure functions (public-key parsing, signature verification by digest, link keys).
"""

from __future__ import annotations

import hashlib
import hmac

from cryptography.exceptions import InvalidSignature, InvalidTag
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey
from cryptography.hazmat.primitives.ciphers.aead import ChaCha20Poly1305
from cryptography.hazmat.primitives.kdf.hkdf import HKDF
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

_RAW = (Encoding.Raw, PublicFormat.Raw)
TAG_BYTES = 16
NO_KEY_TAG = bytes(TAG_BYTES)  # sent when the sender has not authenticated the receiver yet


def prf(key: bytes, *parts: bytes) -> bytes:
    """HMAC-SHA256 over length-prefixed parts (unambiguous concatenation)."""
    msg = b"".join(len(p).to_bytes(4, "little") + p for p in parts)
    return hmac.digest(key, msg, "sha256")


def hkdf(material: bytes, info: bytes, length: int = 32, salt: bytes | None = None) -> bytes:
    """HKDF-SHA256."""
    return HKDF(hashes.SHA256(), length, salt, info).derive(material)


def ed_pub(key: Ed25519PrivateKey) -> bytes:
    return key.public_key().public_bytes(*_RAW)


def x_pub(key: X25519PrivateKey) -> bytes:
    return key.public_key().public_bytes(*_RAW)


def sign(key: Ed25519PrivateKey, domain: bytes, digest: bytes) -> bytes:
    """Ed25519 signature over a domain tag and a 32-byte digest."""
    return key.sign(b"conclave/v1/sig/" + domain + b"/" + digest)


class Verifier:
    """Ed25519 verification, cached by (public key, domain, digest, signature).

    Verification is a pure function of its inputs, so each distinct signed message is verified
    once per simulation no matter how many receivers check it.
    """

    def __init__(self) -> None:
        self._keys: dict[bytes, Ed25519PublicKey | None] = {}
        self._results: dict[tuple[bytes, bytes, bytes, bytes], bool] = {}
        self.calls = 0

    def verify(self, pub: bytes, domain: bytes, digest: bytes, sig: bytes) -> bool:
        key = (pub, domain, digest, sig)
        hit = self._results.get(key)
        if hit is not None:
            return hit
        pk = self._keys.get(pub, False)
        if pk is False:
            try:
                pk = Ed25519PublicKey.from_public_bytes(pub)
            except ValueError:
                pk = None
            self._keys[pub] = pk
        ok = False
        if pk is not None:
            self.calls += 1
            try:
                pk.verify(sig, b"conclave/v1/sig/" + domain + b"/" + digest)
                ok = True
            except InvalidSignature:
                ok = False
        if len(self._results) > 200_000:
            self._results.clear()
        self._results[key] = ok
        return ok


def seal_to(
    recipient_pub: bytes, plaintext: bytes, info: bytes, eph_seed: bytes, nonce: bytes
) -> tuple[bytes, bytes]:
    """Encrypt to an X25519 public key: ephemeral ECDH, HKDF, ChaCha20-Poly1305 (aad = info)."""
    eph = X25519PrivateKey.from_private_bytes(eph_seed)
    eph_pub = x_pub(eph)
    shared = eph.exchange(X25519PublicKey.from_public_bytes(recipient_pub))
    key = hkdf(shared, b"conclave/v1/aead/" + info + eph_pub + recipient_pub)
    return eph_pub, ChaCha20Poly1305(key).encrypt(nonce, plaintext, info)


def open_from(
    recipient: X25519PrivateKey, eph_pub: bytes, nonce: bytes, ciphertext: bytes, info: bytes
) -> bytes | None:
    """Decrypt what ``seal_to`` produced; None if anything fails (wrong key, tampering)."""
    try:
        shared = recipient.exchange(X25519PublicKey.from_public_bytes(eph_pub))
        key = hkdf(shared, b"conclave/v1/aead/" + info + eph_pub + x_pub(recipient))
        return ChaCha20Poly1305(key).decrypt(nonce, ciphertext, info)
    except (InvalidTag, ValueError):
        return None


class LinkKeys:
    """Pairwise MAC keys from static X25519 (keys bound to identities by RSU-signed tokens)."""

    def __init__(self) -> None:
        self._cache: dict[tuple[bytes, bytes, str, str], bytes | None] = {}
        self._macs: dict[tuple[bytes, str, bytes, str], LinkMac | None] = {}

    def mac_for(
        self, own: X25519PrivateKey, own_pub: bytes, own_name: str, peer_pub: bytes, peer: str
    ) -> LinkMac | None:
        """The keyed MAC of the (own, peer) link, derived once per pair of keys."""
        ck = (own_pub, own_name, peer_pub, peer)
        hit = self._macs.get(ck, False)
        if hit is False:
            k = self.key(own, own_pub, own_name, peer_pub, peer)
            hit = self._macs[ck] = None if k is None else LinkMac(k)
        return hit

    def key(
        self, own: X25519PrivateKey, own_pub: bytes, own_name: str, peer_pub: bytes, peer: str
    ) -> bytes | None:
        """The symmetric key of the (own, peer) link; None if the peer key is invalid."""
        a, b = sorted(((own_pub, own_name), (peer_pub, peer)))
        ck = (a[0], b[0], a[1], b[1])
        if ck in self._cache:
            return self._cache[ck]
        try:
            shared = own.exchange(X25519PublicKey.from_public_bytes(peer_pub))
            k: bytes | None = hkdf(
                shared, b"conclave/v1/link/" + a[1].encode() + b"|" + b[1].encode(),
                salt=a[0] + b[0],
            )
        except ValueError:
            k = None
        self._cache[ck] = k
        return k


_MAC_PERSON = b"conclave/v1/mac"


def mac(key: bytes, data: bytes) -> bytes:
    """128-bit link tag: keyed BLAKE2b (a PRF, RFC 7693 keyed mode) over the frame."""
    return hashlib.blake2b(data, key=key, digest_size=TAG_BYTES, person=_MAC_PERSON).digest()


class LinkMac:
    """``mac`` with one fixed key: the keyed BLAKE2b state is set up once and copied per tag."""

    __slots__ = ("state",)

    def __init__(self, key: bytes) -> None:
        self.state = hashlib.blake2b(key=key, digest_size=TAG_BYTES, person=_MAC_PERSON)

    def tag(self, data: bytes) -> bytes:
        h = self.state.copy()
        h.update(data)
        return h.digest()

    def ok(self, data: bytes, tag: bytes) -> bool:
        h = self.state.copy()
        h.update(data)
        return hmac.compare_digest(h.digest(), tag)


def mac_ok(key: bytes | None, data: bytes, tag: bytes) -> bool:
    return key is not None and hmac.compare_digest(mac(key, data), tag)


def sha256(data: bytes) -> bytes:
    return hashlib.sha256(data).digest()
