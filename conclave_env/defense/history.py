"""Digests of a round history, and trust outcomes shared by copies of one episode.

A trust stage's outcome is a pure function of the rounds it scored since ``reset``: their
index, time and agreed reports (every stage here reads nothing else; its randomness comes
from ``reset``). Copies of one episode (the tests of a campaign run, each a copy of the shared
warm-up) that agree on the same reports round after round therefore get the same outcomes.
``TrustMemo`` keeps them under the digest of the whole history (``extend``), so that a copy
whose history matches one already scored reads the outcome instead of scoring again, and
catches up (scores the rounds it read, in order) at the first round that differs: the same
outcomes, bit for bit, and the same state from then on.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from conclave_env.report import SensingReport

#: the digest of the empty history (a reset episode)
ROOT = b"conclave-env/history/v1"
_HEAD = struct.Struct("<qd")  # round, time
_SCALARS = struct.Struct("<dd")  # report time, speed


def extend(prev: bytes, round: int, time: float, reports: dict[str, SensingReport]) -> bytes:
    """The digest of history ``prev`` followed by one round: every field a trust stage reads
    (names, rounds, times, speed; each array's dtype, shape and bytes), in name order."""
    h = hashlib.blake2b(prev, digest_size=32)
    h.update(_HEAD.pack(round, time))
    for name in sorted(reports):
        r = reports[name]
        t = r.tracks
        h.update(repr((name, r.sender, r.round)).encode())
        h.update(_SCALARS.pack(r.time, r.speed))
        for a in (r.pose, r.pose_cov, t.position, t.covariance, t.velocity, t.size, t.heading,
                  t.confidence):  # fmt: skip
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
    return h.digest()


@dataclass
class TrustMemo:
    """Trust outcomes by (stage, history digest), for copies of ONE episode (same seed and
    registry: the digest does not cover what ``reset`` was given). Copies share it: a deep copy
    of the memo is the memo itself."""

    outcomes: dict[tuple[str, bytes], Any] = field(default_factory=dict)

    def __deepcopy__(self, memo: dict) -> TrustMemo:
        return self


def freeze(*arrays: np.ndarray) -> None:
    """Make arrays read-only (a shared outcome's readers must not write into it)."""
    for a in arrays:
        a.flags.writeable = False
