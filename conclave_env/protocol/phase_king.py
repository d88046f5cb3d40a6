"""Phase-king Byzantine agreement (Berman, Garay & Perry 1989), multi-valued, n > 3t.

The underlying consensus that Bosco falls back on when one step does not decide. t + 1 phases
of three synchronous steps (value, propose, king) over authenticated point-to-point links; a
phase with a correct king brings every correct process to the same value, which later phases
keep (validity: if all correct processes start with v, they end with v). Vectorized over all
senders in agreement; the message exchange is a callback, so the same code runs over the
simulated channel and in property tests with arbitrary Byzantine messages.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from conclave_env.protocol.bosco import BoscoConfig

NO_VALUE = -1  # missing message, or "no proposal"

# exchange(phase, step, outgoing) -> received. outgoing (n, S): what each process sends
# (NO_VALUE = nothing for that sender); received (n, n, S): received[q, p] from p at q.
Exchange = Callable[[int, int, np.ndarray], np.ndarray]


def _counts(received: np.ndarray, k: int) -> np.ndarray:
    """counts[q, s, v]: how many processes told q the value v for sender s."""
    n, _, s = received.shape
    # one bincount over every message: value v of cell (q, s) at bin (q * s + s') * (k + 1)
    # + v + 1, bin 0 of each cell collecting "no value" (every negative), then dropped
    cell = (np.arange(n)[:, None, None] * s + np.arange(s)[None, None, :]) * (k + 1)
    keys = cell + np.maximum(received, NO_VALUE) + 1
    return np.bincount(keys.reshape(-1), minlength=n * s * (k + 1)).reshape(n, s, k + 1)[..., 1:]


def king_of(phase: int, n: int) -> int:
    """The king of a phase: process index ``phase`` (t + 1 distinct kings, one is correct)."""
    return phase % n


def phase_king(cfg: BoscoConfig, inputs: np.ndarray, exchange: Exchange) -> np.ndarray:
    """Run t + 1 phases from ``inputs`` (n, S) non-negative ids; return each process's value."""
    n, t = cfg.n, cfg.t
    x = np.asarray(inputs, dtype=np.int64).copy()
    if x.size == 0:
        return x
    rows = np.arange(n)[:, None]
    cols = np.arange(x.shape[1])[None, :]
    for phase in range(t + 1):
        r1 = exchange(phase, 1, x)
        k = int(max(r1.max(initial=0), x.max(initial=0))) + 1
        c1 = _counts(r1, k)
        best1 = c1.argmax(axis=2)
        propose = np.where(c1.max(axis=2) >= n - t, best1, NO_VALUE)
        r2 = exchange(phase, 2, propose)
        k2 = int(max(r2.max(initial=0), x.max(initial=0), k - 1)) + 1
        c2 = _counts(r2, k2)
        z = c2.argmax(axis=2)
        x = np.where(c2.max(axis=2) > t, z, x)
        support = c2[rows, cols, x]  # proposals received for the current value
        king = king_of(phase, n)
        out3 = np.full_like(x, NO_VALUE)
        out3[king] = x[king]
        r3 = exchange(phase, 3, out3)
        kv = r3[:, king, :]
        x = np.where((support < n - t) & (kv >= 0), kv, x)
    return x


def reliable_exchange(phase: int, step: int, outgoing: np.ndarray) -> np.ndarray:
    """Every message delivered to everyone (all processes correct, no loss)."""
    n = outgoing.shape[0]
    return np.broadcast_to(outgoing[None, :, :], (n, *outgoing.shape)).copy()
