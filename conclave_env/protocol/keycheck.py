"""Public-key validity checks for enrollment: Ed25519 points (canonical, on the curve, not of
small order; at enrollment also in the prime-order subgroup) and X25519 keys (no small-order
point), in plain integer arithmetic (RFC 8032)."""

from __future__ import annotations

from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey

_P = 2**255 - 19
_D = -121665 * pow(121666, _P - 2, _P) % _P
_SQRT_M1 = pow(2, (_P - 1) // 4, _P)
_D2 = 2 * _D % _P
L = 2**252 + 27742317777372353535851937790883648493  # the prime order of the base point
_L_DIGITS = [(L >> s) & 15 for s in range(252, -1, -4)]  # base 16, most significant first
_PRIME_ORDER: dict[bytes, bool] = {}  # key bytes -> verdict (a pure function of them)


def _decode_point(pub: bytes) -> tuple[int, int] | None:
    """The affine point of a canonical Ed25519 encoding, or None if it is not one."""
    if len(pub) != 32:
        return None
    n = int.from_bytes(pub, "little")
    y, sign = n & ((1 << 255) - 1), n >> 255
    if y >= _P:
        return None  # non-canonical y
    u, v = (y * y - 1) % _P, (_D * y * y + 1) % _P
    x2 = u * pow(v, _P - 2, _P) % _P
    x = pow(x2, (_P + 3) // 8, _P)
    if (x * x - x2) % _P:
        x = x * _SQRT_M1 % _P
        if (x * x - x2) % _P:
            return None  # not on the curve
    if x == 0 and sign:
        return None  # non-canonical sign of x = 0
    if x & 1 != sign:
        x = _P - x
    return x, y


Ext = tuple[int, int, int, int]


def _add(p: Ext, q: Ext) -> Ext:
    """p + q in extended coordinates (add-2008-hwcd-3, a = -1: complete on Ed25519)."""
    px, py, pz, pt = p
    qx, qy, qz, qt = q
    a = (py - px) * (qy - qx) % _P
    b = (py + px) * (qy + qx) % _P
    c = pt * _D2 * qt % _P
    dd = 2 * pz * qz % _P
    e, f, g, h = b - a, dd - c, dd + c, b + a
    return e * f % _P, g * h % _P, f * g % _P, e * h % _P


def _double(p: Ext) -> Ext:
    """2p in extended coordinates (dbl-2008-hwcd, a = -1)."""
    x, y, z, _ = p
    a, b = x * x % _P, y * y % _P
    c = 2 * z * z % _P
    e = ((x + y) * (x + y) - a - b) % _P
    g = b - a  # a * A + B with a = -1
    f, h = g - c, -a - b
    return e * f % _P, g * h % _P, f * g % _P, e * h % _P


def _times_l(x: int, y: int) -> Ext:
    """[L](x, y): fixed 4-bit windows over L (252 doublings, ~64 additions)."""
    table: list[Ext] = [(0, 1, 1, 0), (x, y, 1, x * y % _P)]
    for _ in range(14):
        table.append(_add(table[-1], table[1]))
    r = table[_L_DIGITS[0]]
    for digit in _L_DIGITS[1:]:
        r = _double(_double(_double(_double(r))))
        if digit:
            r = _add(r, table[digit])
    return r


def ed25519_public_key_prime_order(pub: bytes) -> bool:
    """``ed25519_public_key_ok`` and in the prime-order subgroup: P is not the identity and
    [L]P is, so the order of P is the prime L (a small-order point or a mixed-order key, a
    valid key plus a torsion point, fails: L is odd and not a multiple of any torsion order).
    About 1 ms in pure Python; cached by key bytes, so each distinct key is checked once
    (the enrollment check)."""
    if type(pub) is not bytes:  # before the cache: a bytearray or list is unhashable
        return False
    hit = _PRIME_ORDER.get(pub)
    if hit is None:
        hit = False
        pt = _decode_point(pub)
        if pt is not None and pt != (0, 1):  # (0, 1): the identity, of order 1
            x, y, z, _ = _times_l(*pt)
            hit = x % _P == 0 and (y - z) % _P == 0
        if len(_PRIME_ORDER) >= 4096:
            _PRIME_ORDER.clear()
        _PRIME_ORDER[pub] = hit
    return hit


def ed25519_public_key_ok(pub: bytes) -> bool:
    """A canonical encoding of a curve point that is not of small order.

    With a small-order key (the identity, for one) a forged signature verifies for any
    message. Mixed-order keys (a small-order component added) pass this cheap check (the
    verifier's, per key it sees); enrollment refuses them too (``ed25519_public_key_prime_order``),
    so every certified participant key is of prime order."""
    pt = _decode_point(pub)
    if pt is None:
        return False
    x, y = pt
    x8, y8, z8, _ = _double(_double(_double((x, y, 1, x * y % _P))))
    return not (x8 % _P == 0 and (y8 - z8) % _P == 0)  # small order: [8]P is the identity


def x25519_public_key_ok(pub: bytes) -> bool:
    """32 bytes whose Diffie-Hellman with a fixed key is not the all-zero (small-order) secret."""
    if len(pub) != 32:
        return False
    try:
        _X_PROBE.exchange(X25519PublicKey.from_public_bytes(pub))
    except ValueError:
        return False
    return True


_X_PROBE = X25519PrivateKey.from_private_bytes(bytes(range(32)))
