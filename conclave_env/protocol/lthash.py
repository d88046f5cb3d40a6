"""LtHash16_1024: a lattice-based homomorphic set hash (Bellare-Micciancio; Lewi et al. 2019).

Each element is expanded with SHAKE-256 to 1024 little-endian 16-bit lanes; the hash of a set
is the lane-wise sum mod 2^16 (numpy's uint16 wrap-around). Because sums commute, two parties
can each add a share without revealing the input behind it. Adding the same element 2^16 times
cancels it, so every element is bound to a unique domain tag (and index) before hashing.
"""

from __future__ import annotations

import hashlib

import numpy as np

LANES = 1024
NBYTES = 2 * LANES
_PREFIX = b"conclave/v1/lthash16_1024"


def element(domain: bytes, *parts: bytes) -> np.ndarray:
    """The lane vector of one element, bound to ``domain`` (length-prefixed, unambiguous)."""
    h = hashlib.shake_256(_PREFIX)
    for p in (domain, *parts):
        h.update(len(p).to_bytes(4, "little"))
        h.update(p)
    return np.frombuffer(h.digest(NBYTES), dtype="<u2").astype(np.uint16)


class LtHash:
    """A running LtHash16_1024 value."""

    __slots__ = ("lanes",)

    def __init__(self, lanes: np.ndarray | None = None) -> None:
        self.lanes = np.zeros(LANES, np.uint16) if lanes is None else lanes.astype(np.uint16)

    def add(self, vec: np.ndarray) -> LtHash:
        """Add an element's lanes (mod 2^16)."""
        self.lanes = self.lanes + vec  # uint16 arithmetic wraps
        return self

    def remove(self, vec: np.ndarray) -> LtHash:
        """Remove a previously added element."""
        self.lanes = self.lanes - vec
        return self

    def to_bytes(self) -> bytes:
        return self.lanes.astype("<u2").tobytes()

    @staticmethod
    def from_bytes(data: bytes) -> LtHash:
        if len(data) != NBYTES:
            raise ValueError(f"LtHash16_1024 state is {NBYTES} bytes, got {len(data)}")
        return LtHash(np.frombuffer(data, dtype="<u2"))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, LtHash) and bool(np.array_equal(self.lanes, other.lanes))

    __hash__ = None  # type: ignore[assignment]
