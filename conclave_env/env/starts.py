"""Episode starts kept by key: the next episode of a start already played begins from a copy.

A reset is a pure function of its seed (and the environment's configuration), so every
candidate of a policy search iteration, and every action player of an attack report, that
plays the same seed starts from the same state, warm-up included; every fault player of a
report too, from the same honest rounds before its fault can act (eval/attack/play.py
``_fault_start``). ``EpisodeStarts`` keeps that state (a ``copy()`` of the environment as the
caller's ``reset`` left it, and its observations) and hands out copies of it, so the warm-up
is played once per key, not once per episode: the same episodes
(tests/training/test_search.py, tests/eval/test_attack.py).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any


def _copied(obs: dict) -> dict:
    return {a: o.copy() for a, o in obs.items()}


class EpisodeStarts:
    """At most ``size`` starts (the oldest go first, closed); the caller chooses the key,
    which must name everything the start depends on (one environment's seeds, or the
    configuration with the seed)."""

    def __init__(self, size: int = 16) -> None:
        self.size = int(size)
        self._entries: dict[Hashable, tuple[Any, dict]] = {}

    def __len__(self) -> int:
        return len(self._entries)

    def start(self, key: Hashable, reset: Callable[[], tuple[Any, dict]]) -> tuple[Any, dict]:
        """(environment to play, its first observations) for ``key``: a copy of the kept
        start, or else ``reset()``'s (environment, observations), whose start is kept."""
        kept = self._entries.get(key)
        if kept is not None:
            env, obs = kept
            return env.copy(), _copied(obs)
        env, obs = reset()
        while len(self._entries) >= self.size:
            self._drop_oldest()
        self._entries[key] = (env.copy(), _copied(obs))
        return env, obs

    def _drop_oldest(self) -> None:
        env, _ = self._entries.pop(next(iter(self._entries)))
        env.close()

    def clear(self) -> None:
        """Close and forget every kept start."""
        while self._entries:
            self._drop_oldest()
