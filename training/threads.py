"""Torch's threads in a training process: one by default, set for a run and restored after.

Measured on a 2-core machine: torch's default of one thread per core made PPO several times
slower than one thread per process, with the environments' workers competing for the same cores
(SuperSuit 15 against 72 rounds/s). SB3 training (``train_attacker``), the RLlib example and
the SuperSuit recipe all run with ``torch_threads_set``; each says the count it used.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

DEFAULT_TORCH_THREADS = 1


@contextmanager
def torch_threads_set(threads: int = DEFAULT_TORCH_THREADS) -> Iterator[int]:
    """Run the block with torch using ``threads`` intra-op threads in this process; the count
    before is restored on leaving, so a caller's own setting survives a training run. Without
    torch installed there is nothing to set (training then says what to install)."""
    try:
        import torch
    except ImportError:
        yield int(threads)
        return

    before = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        yield int(threads)
    finally:
        torch.set_num_threads(before)
