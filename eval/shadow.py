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
from dataclasses import dataclass, field

import numpy as np

from conclave_env.defense.base import FusedTracks
from conclave_env.defense.history import ROOT, extend
from conclave_env.defense.trust_base import NoTrust
from conclave_env.env.outcome import picture_error


@dataclass
class ShadowCache:
    """Shadow results of one work unit (one registry), by the digest of the history that
    produced them (``conclave_env.defense.history.extend`` from ``ROOT``)."""

    #: history digest -> (the round's fused output, RMSE per (truth, seen) of the round)
    results: dict[bytes, tuple[FusedTracks, dict[bytes, float | None]]] = field(
        default_factory=dict
    )
    #: history digest -> a NoTrust state after that history, never stepped (copied to resume)
    states: dict[bytes, NoTrust] = field(default_factory=dict)
    registry: tuple | None = None  # the participants every Shadow of the cache fuses


class Shadow:
    """One trace's no-trust fusion, computed only where the unit's cache does not hold it."""

    def __init__(self, cache: ShadowCache, participants: tuple, base: bytes | None = None):
        self.cache = cache
        self.participants = tuple(participants)
        if cache.registry is None:
            cache.registry = self.participants
        elif cache.registry != self.participants:
            raise ValueError("a ShadowCache holds the fusions of one registry")
        #: the history the state is resumed from (None: the episode's start, a fresh NoTrust)
        self.base = base
        self.chain = base if base is not None else ROOT
        self.pending: list[tuple[int, float, dict]] = []  # rounds read from the cache since
        self.live: NoTrust | None = None

    def rmse(
        self,
        round: int,
        time: float,
        agreed: dict,
        truth: np.ndarray,
        seen: np.ndarray,
        history: bytes | None = None,
    ):
        """This round's no-trust picture error (``picture_error(...).rmse_m``). ``history``:
        the digest of the history with this round, if the defense computed it already (its
        ``history``: the same digest of the same reports since the same reset)."""
        self.chain = history if history is not None else extend(self.chain, round, time, agreed)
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
