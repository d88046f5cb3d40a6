"""Worker processes that end with their parent: no orphans when a campaign is killed.

A process pool's workers outlive a parent killed with SIGKILL (they are re-parented to init and
keep computing). ``exit_with_parent`` is a pool initializer: it starts a daemon thread in the
worker that ends the worker as soon as its parent process is gone. ``WorkerPool`` is the
ordered ``map`` over such workers that the policy search and attack discovery share.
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


def _start_worker(parent_pid: int, initializer, initargs: tuple) -> None:
    exit_with_parent(parent_pid)
    if initializer is not None:
        initializer(*initargs)


class WorkerPool:
    """``map`` of a picklable function over tasks, in this process (``workers`` 1) or in a
    pool of spawned processes that end with their parent and live until ``close`` (so each
    keeps what it built, e.g. a cached game, from one ``map`` to the next).

    Results come back in the tasks' order; ``on_result`` is called as each finishes (a
    progress bar). A failed task or Ctrl-C cancels the tasks not started and re-raises."""

    def __init__(self, workers: int, initializer=None, initargs: tuple = ()) -> None:
        self._pool = None
        if workers > 1:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(
                workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_start_worker,
                initargs=(os.getpid(), initializer, tuple(initargs)),
            )

    def map(self, fn, tasks: list, on_result=None) -> list:
        if self._pool is None:
            out = []
            for t in tasks:
                out.append(fn(t))
                if on_result is not None:
                    on_result()
            return out
        from concurrent.futures import as_completed

        futures = {self._pool.submit(fn, t): i for i, t in enumerate(tasks)}
        out = [None] * len(tasks)
        try:
            for fut in as_completed(futures):
                out[futures[fut]] = fut.result()
                if on_result is not None:
                    on_result()
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
