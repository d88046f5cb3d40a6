"""Running a campaign: groups of tests on a local process pool or on Ray, appended as they end.

A unit is every unfinished test of one run (or of one (defense, run), split when there are few
runs); tests of one (defense, run) share the warm-up. Results do not depend on the number of
workers or the backend: each unit's computation depends only on the spec, and rows are written
in the order units finish but identified by test id.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from queue import Empty

from tqdm import tqdm

from conclave_env.errors import ConfigError
from conclave_env.workers import exit_with_parent
from eval.report import build_report, console_table
from eval.runner import iter_group, run_group
from eval.spec import CampaignSpec, TestSpec
from eval.store import Appender, open_folder

#: work units per worker when a campaign has few (defense, run) groups: a group is then split so
#: that every worker has work until the end
UNITS_PER_WORKER = 2


def groups_of(
    tests: list[TestSpec], chunk: int | None = None, workers: int = 1
) -> list[list[TestSpec]]:
    """Work units, the costliest first: each run's tests, one warm-up per (defense, run).

    A unit is every test of one run (all defenses: their no-trust fusions of the same agreed
    reports are computed once, eval/shadow.py) when the campaign has at least
    ``UNITS_PER_WORKER x workers`` runs. Otherwise the units are (defense, run) groups, each
    split into equal chunks, enough for every worker. ``chunk`` caps the tests per unit instead
    (``chunk=1``: one warm-up per test). Splitting only repeats work: the results are the same.
    """
    runs: dict[int, list[TestSpec]] = {}
    for t in tests:
        runs.setdefault(t.run, []).append(t)
    if chunk is None and len(runs) >= UNITS_PER_WORKER * workers:
        return sorted(runs.values(), key=lambda g: (-len(g), -g[0].start))
    by_run: dict[tuple[str, int], list[TestSpec]] = {}
    for t in tests:
        by_run.setdefault((t.defense, t.run), []).append(t)
    if chunk is None:
        parts = -(-UNITS_PER_WORKER * workers // max(1, len(by_run)))
    out = []
    for group in by_run.values():
        n = -(-len(group) // chunk) if chunk is not None else min(parts, len(group))
        size = -(-len(group) // n)
        out += [group[i : i + size] for i in range(0, len(group), size)]
    # longest first (most tests, then the longest warm-up), so that no worker starts a long
    # unit when the others are about to finish
    return sorted(out, key=lambda g: (-len(g), -g[0].start))


_QUEUE = None  # a worker's channel to the campaign (set by _init_worker)


def _init_worker(queue, parent_pid: int) -> None:
    global _QUEUE
    _QUEUE = queue
    exit_with_parent(parent_pid)


def _run_group_queued(spec, group, bank) -> None:
    for item in iter_group(spec, group, bank):
        _QUEUE.put(item)


def _run_local(spec, groups, bank, workers) -> Iterator[list]:
    """Yields results test by test: workers put each finished test on a shared queue.

    Workers watch the campaign process and end when it dies (SIGKILL included); there is no
    manager process, so nothing is left running after a kill.
    """
    if workers == 1:
        for g in groups:
            for item in iter_group(spec, g, bank):
                yield [item]
        return
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    expected = sum(len(g) for g in groups)
    pool = ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=_init_worker, initargs=(queue, os.getpid())
    )
    with pool:
        pending = {pool.submit(_run_group_queued, spec, g, bank) for g in groups}
        received = 0
        while received < expected:
            try:
                item = queue.get(timeout=0.2)
            except Empty:
                done = {f for f in pending if f.done()}
                pending -= done
                for fut in done:
                    fut.result()  # re-raise a worker's error here
                if not pending and queue.empty():
                    # every group returned: its items are in the pipe, so a longer wait is safe
                    item = queue.get(timeout=30.0)
                else:
                    continue
            received += 1
            yield [item]
    queue.close()


def _run_ray(spec, groups, bank, address) -> Iterator[list]:
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "backend", "Ray is not installed: pip install 'conclave-env[ray]'"
        ) from None
    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    remote = ray.remote(run_group)
    pending = [remote.remote(spec, g, bank) for g in groups]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield ray.get(done[0])


def run_campaign(
    spec: CampaignSpec,
    out: Path,
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    resume: bool = False,
    bank: Path | None = None,
    progress: bool = True,
) -> dict:
    """Run every unfinished test of ``spec`` into folder ``out``; returns summary.json's content."""
    if backend not in ("local", "ray"):
        raise ConfigError("backend", f"must be 'local' or 'ray', got {backend!r}")
    if address is not None and backend != "ray":
        raise ConfigError("address", "--address goes with --backend ray")
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("workers", f"must be a positive integer, got {workers!r}")
    out = Path(out)
    from conclave_env.scene.bank import SceneBank

    if bank is None:
        bank = SceneBank.default(show_progress=progress).folder  # record it once, up front
    needed = spec.start_range[1] - 1.0 + spec.window_s + 1.0
    held = SceneBank(bank).spec.duration_s
    if held < needed + 1.0:
        raise ConfigError(
            "bank", f"the campaign needs {needed:g} s of traffic per run; the bank holds {held:g} s"
        )
    done = open_folder(out, spec, resume)
    todo = [t for t in spec.tests() if t.test_id not in done]
    groups = groups_of(todo, workers=workers)
    appender = Appender(out)
    try:
        with tqdm(total=len(todo), desc="campaign", unit="test", disable=not progress) as bar:
            source = (
                _run_ray(spec, groups, bank, address)
                if backend == "ray"
                else _run_local(spec, groups, bank, min(workers, max(1, len(groups))))
            )
            for result in source:
                for row, trace in result:
                    appender.add(row, trace)
                    bar.update(1)
    finally:
        appender.close()
    return build_report(out)


__all__ = ["console_table", "run_campaign"]
