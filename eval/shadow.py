"""The campaign's "RMSE without trust": each test's agreed reports fused by NoTrust, once.

The shadow fusion of a test (``NoTrust``, the paper's baseline) is a pure function of the rounds
it fused: their round index, time and agreed reports, from the episode's start. Tests of one run
often fuse the very same rounds: every test repeats the run's fault-free warm-up, a fault the
protocol refuses leaves the agreed reports as they were, and CONClave and TruPercept agree on
the same reports whenever no transmit fault acts (the paper protocol: all but a few tests of
each run). So each work unit keeps a ``ShadowCache``: every fused round's output under the
digest of the whole history that produced it. A test's ``Shadow`` reads the cache while its
history matches one already fused, and fuses only from the first round that differs (replaying
the rounds it skipped on a copy of the last state it branched from): the same values, bit for
bit, as fusing every round.
"""

from __future__ import annotations

import copy
import hashlib
import struct
from dataclasses import dataclass, field

import numpy as np

from conclave_env.defense.base import FusedTracks
from conclave_env.defense.trust_base import NoTrust
from conclave_env.env.outcome import picture_error
from conclave_env.report import SensingReport

_HEAD = struct.Struct("<qd")  # round, time
_SCALARS = struct.Struct("<dd")  # report time, speed


def _arrays(r: SensingReport) -> tuple[np.ndarray, ...]:
    t = r.tracks
    return (r.pose, r.pose_cov, t.position, t.covariance, t.velocity, t.size, t.heading,
            t.confidence)  # fmt: skip


def chain(prev: bytes, round: int, time: float, agreed: dict[str, SensingReport]) -> bytes:
    """The digest of a history ``prev`` extended by one round's agreed reports: every field
    NoTrust reads (names, round, times, speed; each array's dtype, shape and bytes)."""
    h = hashlib.blake2b(prev, digest_size=32)
    h.update(_HEAD.pack(round, time))
    for name in sorted(agreed):
        r = agreed[name]
        h.update(repr((name, r.sender, r.round)).encode())
        h.update(_SCALARS.pack(r.time, r.speed))
        for a in _arrays(r):
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return h.digest()


@dataclass
class ShadowCache:
    """Shadow results of one work unit, by the digest of the history that produced them."""

    #: history digest -> (the round's fused output, RMSE per (truth, seen) of the round)
    results: dict[bytes, tuple[FusedTracks, dict[bytes, float | None]]] = field(
        default_factory=dict
    )
    #: history digest -> a NoTrust state after that history, never stepped (copied to resume)
    states: dict[bytes, NoTrust] = field(default_factory=dict)


class Shadow:
    """One trace's no-trust fusion, computed only where the unit's cache does not hold it."""

    def __init__(self, cache: ShadowCache, participants: tuple, base: bytes | None = None):
        self.cache = cache
        self.participants = tuple(participants)
        #: the history the state is resumed from (None: the episode's start, a fresh NoTrust)
        self.base = base
        self.chain = base if base is not None else repr(self.participants).encode()
        self.pending: list[tuple[int, float, dict]] = []  # rounds read from the cache since
        self.live: NoTrust | None = None

    def rmse(self, round: int, time: float, agreed: dict, truth: np.ndarray, seen: np.ndarray):
        """This round's no-trust picture error (``picture_error(...).rmse_m``)."""
        self.chain = chain(self.chain, round, time, agreed)
        ctx = hashlib.blake2b(truth.tobytes() + b"|" + seen.tobytes(), digest_size=32).digest()
        ctx += repr((truth.shape, seen.shape)).encode()
        if self.live is None:
            hit = self.cache.results.get(self.chain)
            if hit is not None:
                self.pending.append((round, time, agreed))
                fused, by_ctx = hit
                if ctx not in by_ctx:
                    by_ctx[ctx] = picture_error(fused, truth, seen).rmse_m
                return by_ctx[ctx]
            self._resume()
        out = self.live.score(round, time, agreed)
        err = picture_error(out.fused, truth, seen).rmse_m
        self.cache.results.setdefault(self.chain, (out.fused, {ctx: err}))
        return err

    def _resume(self) -> None:
        """Make the state live: the branch point's state, then the rounds read since."""
        if self.base is None:
            self.live = NoTrust()
            self.live.reset(self.participants, np.random.default_rng(0))
        else:
            self.live = copy.deepcopy(self.cache.states[self.base])
        for r, t, agreed in self.pending:
            self.live.score(r, t, agreed)
        self.pending = []

    def fork(self) -> Shadow:
        """An independent continuation (for a test branching off the shared warm-up)."""
        if self.chain not in self.cache.states:
            if self.live is None:
                self._resume()
            self.cache.states[self.chain] = copy.deepcopy(self.live)
        return Shadow(self.cache, self.participants, self.chain)
