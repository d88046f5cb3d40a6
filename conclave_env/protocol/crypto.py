"""Thin, cached wrappers over ``cryptography``: Ed25519, X25519 + HKDF + ChaCha20-Poly1305, HMAC.

Nothing here is hand-rolled cryptography; the wrappers fix domain separation and cache the
results of pure functions (public-key parsing, signature verification by digest, link keys).
"""

from __future__ import annotations

import copy
import hashlib
import hmac
from collections.abc import Callable
from typing import Any, ClassVar

from cryptography.exceptions import InvalidSignature, InvalidTag
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey
from cryptography.hazmat.primitives.ciphers.aead import ChaCha20Poly1305
from cryptography.hazmat.primitives.kdf.hkdf import HKDF
from cryptography.hazmat.primitives.serialization import (
    Encoding,
    NoEncryption,
    PrivateFormat,
    PublicFormat,
)

from conclave_env.protocol.keycheck import ed25519_public_key_ok

_RAW = (Encoding.Raw, PublicFormat.Raw)
_RAW_PRIVATE = (Encoding.Raw, PrivateFormat.Raw, NoEncryption())
TAG_BYTES = 16
NO_KEY_TAG = bytes(TAG_BYTES)  # sent when the sender has not authenticated the receiver yet


# --- copying and pickling -------------------------------------------------------------------
# ``cryptography`` key objects (and hashlib states) cannot be pickled or deep-copied. Objects
# that hold them carry the keys' raw bytes in their pickled / copied state and rebuild the key
# objects from them: the same keys, so the same signatures, exchanges and transcript bytes.

_KEY_KINDS: dict[str, tuple[type, Callable[[bytes], Any]]] = {
    "ed25519": (Ed25519PrivateKey, Ed25519PrivateKey.from_private_bytes),
    "x25519": (X25519PrivateKey, X25519PrivateKey.from_private_bytes),
    "ed25519-pub": (Ed25519PublicKey, Ed25519PublicKey.from_public_bytes),
    "x25519-pub": (X25519PublicKey, X25519PublicKey.from_public_bytes),
}


def dump_key(key: Any) -> tuple[str, bytes] | None:
    """A key object (or None) as (kind, raw bytes), which pickle and deepcopy handle."""
    if key is None:
        return None
    for kind, (cls, _) in _KEY_KINDS.items():
        if isinstance(key, cls):
            if kind.endswith("-pub"):
                return kind, key.public_bytes(*_RAW)
            return kind, key.private_bytes(*_RAW_PRIVATE)
    raise TypeError(f"cannot copy key of type {type(key).__name__}")


def load_key(state: tuple[str, bytes] | None) -> Any:
    """The key object ``dump_key`` described."""
    if state is None:
        return None
    kind, raw = state
    return _KEY_KINDS[kind][1](raw)


#: a deepcopy memo entry (``memo[SHARE_KEYS] = True``, an id no object has) under which copies
#: share the key objects and link MACs, which are immutable, and the caches of pure functions
#: (``_SHALLOW``), instead of rebuilding or copying them (``Defense.fork``,
#: conclave_env/defense/base.py; plain deep copies own theirs)
SHARE_KEYS = -1


class KeyHolder:
    """Mixin: pickle and deepcopy support for an object that holds key objects.

    ``_KEYS`` names attributes holding a key (or None), ``_KEY_MAPS`` dicts whose values are
    keys (or None); in the state they are raw bytes (``dump_key``), rebuilt by ``load_key``.
    ``_SHALLOW`` names caches of pure functions whose keys and values are all immutable (bytes,
    str, numbers, frozen records of those), each key holding every input its value depends on:
    a plain deep copy gets a ``dict`` copy of them, which is the same thing, only without walking
    every entry; a fork (``SHARE_KEYS``) shares the very dicts, so what one copy verified or
    derived, every copy of the episode reads (the counterfactual round re-checks the unchanged
    messages of the real one). ``_FORK_SHARED`` names caches of pure functions whose values hold
    key material (link MACs): a fork shares the very dicts too, a plain deep copy copies them
    deeply, so that it holds its own keys. Everything else is copied (or pickled) as usual.
    """

    _KEYS: ClassVar[tuple[str, ...]] = ()
    _KEY_MAPS: ClassVar[tuple[str, ...]] = ()
    _SHALLOW: ClassVar[tuple[str, ...]] = ()
    _FORK_SHARED: ClassVar[tuple[str, ...]] = ()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for a in self._KEYS:
            if a in state:
                state[a] = dump_key(state[a])
        for a in self._KEY_MAPS:
            if a in state:
                state[a] = {k: dump_key(v) for k, v in state[a].items()}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        for a in self._KEYS:
            if a in state:
                state[a] = load_key(state[a])
        for a in self._KEY_MAPS:
            if a in state:
                state[a] = {k: load_key(v) for k, v in state[a].items()}
        self.__dict__.update(state)

    def __deepcopy__(self, memo: dict) -> Any:
        new = memo[id(self)] = object.__new__(type(self))
        if memo.get(SHARE_KEYS):
            state = self.__dict__.copy()
            kept = {
                a: state.pop(a)
                for a in self._KEYS + self._SHALLOW + self._FORK_SHARED
                if a in state
            }
            kept.update({a: dict(state.pop(a)) for a in self._KEY_MAPS if a in state})
            state = copy.deepcopy(state, memo)
            state.update(kept)
            new.__dict__.update(state)
            return new
        state = self.__getstate__()
        shallow = {a: dict(state.pop(a)) for a in self._SHALLOW if a in state}
        state = copy.deepcopy(state, memo)
        state.update(shallow)
        new.__setstate__(state)
        return new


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


#: (id(key), domain, digest) -> (key, signature); the key is kept alive with its entry, so ids
#: stay unique. Ed25519 signing is deterministic (RFC 8032), so a message signed again under the
#: same key (a counterfactual round, a campaign's copies of one episode) gets the same bytes.
#: Bounded in all (not per key): a worker signs under many episodes' keys.
_SIGNED: dict[tuple[int, bytes, bytes], tuple[Ed25519PrivateKey, bytes]] = {}
_SIGNED_MAX = 20_000


def sign(key: Ed25519PrivateKey, domain: bytes, digest: bytes) -> bytes:
    """Ed25519 signature over a domain tag and a 32-byte digest (each distinct one made once)."""
    memo = (id(key), domain, digest)
    hit = _SIGNED.get(memo)
    if hit is not None and hit[0] is key:
        return hit[1]
    sig = key.sign(b"conclave/v1/sig/" + domain + b"/" + digest)
    if len(_SIGNED) >= _SIGNED_MAX:
        _SIGNED.clear()
    _SIGNED[memo] = (key, sig)
    return sig


class Verifier(KeyHolder):
    """Ed25519 verification, cached by (public key, domain, digest, signature).

    Verification is a pure function of its inputs, so each distinct signed message is verified
    once per episode (the protocol builds a fresh cache at each reset; forks and copies of the
    episode share it) no matter how many receivers check it.
    """

    _KEY_MAPS = ("_keys",)
    _SHALLOW = ("_results",)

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
                pk = Ed25519PublicKey.from_public_bytes(pub) if ed25519_public_key_ok(pub) else None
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
        if len(self._results) > 30_000:  # bounded: forks share it (a campaign unit)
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


class LinkKeys(KeyHolder):
    """Pairwise MAC keys from static X25519 (keys bound to identities by RSU-signed tokens).

    Both maps are caches of pure functions of their keys; forks share them (a ``LinkMac`` is
    immutable: its state is only ever copied)."""

    _SHALLOW = ("_cache",)
    _FORK_SHARED = ("_macs",)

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
                shared,
                b"conclave/v1/link/" + a[1].encode() + b"|" + b[1].encode(),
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

    __slots__ = ("key", "state")

    def __init__(self, key: bytes) -> None:
        self.key = key
        self.state = hashlib.blake2b(key=key, digest_size=TAG_BYTES, person=_MAC_PERSON)

    def __deepcopy__(self, memo: dict) -> LinkMac:
        if memo.get(SHARE_KEYS):
            return self  # ``state`` is only ever copied, never updated in place
        new = LinkMac.__new__(LinkMac)
        new.key, new.state = self.key, self.state.copy()
        return new

    def __reduce__(self) -> tuple:
        return LinkMac, (self.key,)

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
