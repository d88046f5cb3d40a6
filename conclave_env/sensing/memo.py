"""Sensing shared between copies of one episode that sense the same round the same way.

A campaign runs each test once per defense, every copy from a warm-up of the same seed and
scene, and sensing never reads the defense: the copies sense identical rounds (the same truth,
the same random stream, the same faults), each at the full cost of the sense, localize and
local-fusion stages. A ``SensingMemo`` handed to every copy (``ConclaveParallelEnv.share_sensing``)
computes each such round once.

The key holds every input the stages read: the pipeline's own fingerprint (configuration, scene
centre, drawn imperfections), the round, a digest of the truth window, the random generator's
state and a serialization of the faults of the sensing stages (their parameters and any state
they drew; a report or transmit fault acts after sensing, and what it drew is in the random
generator's state, so copies differing only there share their sensing too). The value
is the round's ``RoundSensing`` (its arrays made read-only: copies share it, nobody may write
it), the generator's state after the round and the state of any sensing fault the round
changed (E5's per-vehicle decisions), which a hit restores, so the stream and the faults go on
as if the round had been computed. A different input is a different key: computed, never shared.
"""

from __future__ import annotations

import hashlib
import pickle
from collections import OrderedDict
from dataclasses import fields, is_dataclass
from typing import Any

import numpy as np

#: the window's arrays that sensing reads, in a fixed order
_WINDOW = ("times", "ids", "valid", "position", "heading", "speed", "length", "width", "cav_index")


def window_digest(window: Any) -> bytes:
    """A digest of a TruthWindow's arrays (shapes and dtypes included)."""
    h = hashlib.blake2b(digest_size=20)
    for name in _WINDOW:
        a = np.ascontiguousarray(getattr(window, name))
        h.update(f"{name}{a.dtype.str}{a.shape}".encode())
        h.update(a.data)
    return h.digest()


#: how ``freeze_all`` walks a type: field names (a dataclass), _DICT, _SEQUENCE or () (a leaf)
_WALK: dict[type, Any] = {}
_DICT, _SEQUENCE = "dict", "sequence"


def _walk_of(kind: type) -> Any:
    if is_dataclass(kind):
        return tuple(f.name for f in fields(kind))
    if issubclass(kind, dict):
        return _DICT
    if issubclass(kind, list | tuple):
        return _SEQUENCE
    return ()


def freeze_all(obj: Any) -> None:
    """Make every numpy array reachable through dataclasses, dicts and tuples read-only (the
    recursive form of ``conclave_env.defense.history.freeze``, which takes arrays).

    A stack, not recursion, and each type's fields looked up once: it runs on every round a
    memo stores."""
    stack = [obj]
    pop, push, extend = stack.pop, stack.append, stack.extend
    while stack:
        o = pop()
        if isinstance(o, np.ndarray):
            o.flags.writeable = False
            continue
        kind = type(o)
        walk = _WALK.get(kind)
        if walk is None:
            walk = _WALK[kind] = _walk_of(kind)
        if walk is _DICT:
            extend(o.values())
        elif walk is _SEQUENCE:
            extend(o)
        else:
            for name in walk:
                push(getattr(o, name))


class SensingMemo:
    """A bounded map from a round's sensing inputs to its outputs (least recently used out).

    The default size (128 rounds, about 6 MB) holds the rounds of the last two tests of a
    campaign unit that takes its defenses' tests in turn (60 rounds each), not a whole warm-up
    (up to 500 rounds): the warm-ups are sensed once per defense.

    Copies of an environment share one memo: ``copy.deepcopy`` returns the memo itself, and a
    pickle (a worker process) gets a fresh empty one. ``hits`` and ``misses`` count lookups.
    """

    def __init__(self, size: int = 128) -> None:
        self.size = int(size)
        self._entries: OrderedDict[tuple, tuple[Any, dict, Any, bytes | None]] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def __deepcopy__(self, memo: dict) -> SensingMemo:
        return self

    def __reduce__(self):
        return (SensingMemo, (self.size,))

    def __len__(self) -> int:
        return len(self._entries)

    @staticmethod
    def key(
        pipeline_print: bytes, round_index: int, window: Any, rng: np.random.Generator, faults
    ) -> tuple | None:
        """Every input of one round's sensing, hashable; None if a fault cannot be serialized
        (a plug-in fault holding, say, a lambda): that round is then sensed, not shared."""
        try:
            described = pickle.dumps(tuple(faults), protocol=5)
        except (pickle.PicklingError, TypeError, AttributeError):
            return None
        return (
            pipeline_print,
            int(round_index),
            window_digest(window),
            pickle.dumps(rng.bit_generator.state, protocol=5),
            described,
        )

    def get(self, key: tuple) -> tuple[Any, dict, Any, bytes | None] | None:
        """(sensing, generator state after it, imperfections after it, the sensing faults
        after it: pickled where the round changed their state, else None), or None."""
        hit = self._entries.get(key)
        if hit is None:
            self.misses += 1
            return None
        self._entries.move_to_end(key)
        self.hits += 1
        return hit

    def put(
        self,
        key: tuple,
        sensing: Any,
        rng_state: dict,
        imperfections: Any,
        faults_after: bytes | None = None,
    ) -> None:
        freeze_all(sensing)
        if faults_after == key[4]:  # no fault's state changed: nothing to restore on a hit
            faults_after = None
        self._entries[key] = (sensing, rng_state, imperfections, faults_after)
        if len(self._entries) > self.size:
            self._entries.popitem(last=False)
