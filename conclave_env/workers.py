"""Worker processes that end with their parent: no orphans when a campaign is killed.

A process pool's workers outlive a parent killed with SIGKILL (they are re-parented to init and
keep computing). ``exit_with_parent`` is a pool initializer: it starts a daemon thread in the
worker that ends the worker as soon as its parent process is gone.
"""

from __future__ import annotations

import os
import threading
import time

#: how often a worker checks that its parent is alive (seconds)
POLL_S = 0.25


def _watch(parent_pid: int, poll_s: float) -> None:
    while True:
        if os.getppid() != parent_pid:  # re-parented: the parent died
            os._exit(1)
        time.sleep(poll_s)


def exit_with_parent(parent_pid: int, poll_s: float = POLL_S) -> None:
    """Pool initializer: end this worker within ``poll_s`` of its parent ``parent_pid`` dying."""
    if os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(target=_watch, args=(parent_pid, poll_s), daemon=True).start()
