"""Worker processes that end with their parent: no orphans when a campaign is killed.

A process pool's workers outlive a parent killed with SIGKILL (they are re-parented to init and
keep computing). ``exit_with_parent`` is a pool initializer: it starts a daemon thread in the
worker that ends the worker as soon as its parent process is gone. ``WorkerPool`` is the
ordered ``map`` over such workers that the policy search and attack discovery share.

``run_fresh`` runs jobs in fresh interpreters (``python -c``) instead: multiprocessing's spawn
re-imports the caller's ``__main__`` in every worker, which re-runs a script without an
``if __name__ == "__main__":`` guard (and so fails with ``BrokenProcessPool``); a fresh
interpreter imports only the job's module, so it works the same from a script, a notebook or
``python -c``. The scene bank records this way on first use.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence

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


#: the environment variable that gives a fresh interpreter its parent's pid
PARENT_ENV = "CONCLAVE_PARENT_PID"

_CHILD = (
    "import sys; from conclave_env.workers import _fresh_main; "
    "sys.exit(_fresh_main(sys.argv[1], sys.argv[2]))"
)


def _fresh_main(target: str, kwargs_json: str) -> int:
    """A fresh interpreter's job: ``module:function(**kwargs)``, ended with its parent."""
    parent = os.environ.get(PARENT_ENV)
    if parent is not None:
        exit_with_parent(int(parent))
    module, _, name = target.partition(":")
    getattr(importlib.import_module(module), name)(**json.loads(kwargs_json))
    return 0


def _child_path() -> str:
    """The parent's import path for a child (``""``, the script's or cwd, made absolute)."""
    return os.pathsep.join(os.path.abspath(p) if p in ("", ".") else p for p in sys.path)


class FreshJobError(RuntimeError):
    """A job run by ``run_fresh`` exited with an error; the message holds its stderr's end."""


def run_fresh(
    target: str,
    jobs: Sequence[dict],
    workers: int,
    on_done: Callable[[int], None] | None = None,
    poll_s: float = 0.05,
) -> None:
    """Run ``target`` (``"module:function"``, called with each job's keyword arguments, which
    must be JSON) in fresh interpreters, at most ``workers`` at once.

    Each child imports only ``target``'s module (never the caller's ``__main__``), gets the
    caller's ``sys.path`` and ends if the caller dies. ``on_done(i)`` is called as job ``i``
    finishes. A failed job raises FreshJobError (with its stderr's last lines) after the
    running ones are stopped; so does Ctrl-C (re-raised as it is).
    """
    env = dict(os.environ, PYTHONPATH=_child_path(), **{PARENT_ENV: str(os.getpid())})
    pending = list(enumerate(jobs))
    running: dict[int, tuple[subprocess.Popen, object]] = {}
    try:
        while pending or running:
            while pending and len(running) < max(1, workers):
                i, kwargs = pending.pop(0)
                err = tempfile.TemporaryFile()
                argv = [sys.executable, "-c", _CHILD, target, json.dumps(kwargs)]
                proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=err)
                running[i] = (proc, err)
            finished = [i for i, (proc, _) in running.items() if proc.poll() is not None]
            if not finished:
                time.sleep(poll_s)
            for i in finished:
                proc, err = running.pop(i)
                err.seek(0)
                tail = err.read().decode(errors="replace").strip().splitlines()[-15:]
                err.close()
                if proc.returncode != 0:
                    raise FreshJobError(
                        f"{target} job {i} exited with {proc.returncode}:\n" + "\n".join(tail)
                    )
                if on_done is not None:
                    on_done(i)
    finally:
        for proc, err in running.values():
            proc.kill()
            proc.wait()
            err.close()
