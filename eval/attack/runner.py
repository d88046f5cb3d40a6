"""Attack discovery's run: every player against every defense on the same seeds; the folder.

Each episode is a pure function of its defense, player and seed, played by a pool of worker
processes; the honest episode of each (defense, seed) is the counterfactual every other player's
damage is measured against. Writes results.csv, summary.json (model paths relative to the
folder), report.md and the plots.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import conclave_env
from agents.learned import SEARCH_ALGORITHMS
from conclave_env.env.outcome import RewardWeights
from conclave_env.errors import ConfigError
from conclave_env.io import atomic_write_text
from conclave_env.workers import WorkerPool
from eval.attack.measures import RESULT_FIELDS, action_stats, by_target, measure, summarize
from eval.attack.play import STARTS, Episode, play_episode
from eval.attack.reporting import report
from eval.attack.roster import parse_targets, players

DEFENSES = ("conclave", "trupercept", "none")
DEFAULT_ROUNDS = 40
DEFAULT_SEEDS = (0,)


def run_attack(
    out: str | Path,
    defenses: Sequence[str] = DEFENSES,
    target: str | Sequence[str] = "cav_1",
    faults: Sequence[str] | None = None,
    n_steps: int = 1,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    rounds: int = DEFAULT_ROUNDS,
    warmup: int = 0,
    models: Sequence[str | Path] = (),
    bank: str | Path | None = None,
    weights: RewardWeights | dict | None = None,
    progress: bool = True,
    workers: int = 1,
) -> dict[str, Any]:
    """Play every player against every defense on ``seeds``; write the folder; the summary.

    ``workers`` processes play the episodes; each is a pure function of its defense, player
    and seed, so the folder is the same with 1 worker or many (tested)."""
    from conclave_env.defense import DEFENSES as KNOWN

    for d in defenses:
        if d not in KNOWN:
            raise ConfigError("defenses", f"unknown defense {d!r} (known: {', '.join(KNOWN)})")
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 2:
        raise ConfigError("rounds", f"must be an integer >= 2, got {rounds!r}")
    if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise ConfigError("seeds", f"must be non-negative integers, got {seeds!r}")
    if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 0:
        raise ConfigError("warmup", f"must be a non-negative integer, got {warmup!r}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise ConfigError("steps", f"must be a positive integer, got {n_steps!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("workers", f"must be a positive integer, got {workers!r}")
    weights = RewardWeights.create(weights)
    target = parse_targets(target)
    unknown = [t for t in target if t not in conclave_env.ScenarioConfig.create().agent_names]
    if unknown:
        raise ConfigError("target", f"unknown participants {unknown}")
    roster = players(target, faults, n_steps, models)
    conclave_env.parallel_env(bank=bank, max_rounds=warmup + rounds).close()  # bank long enough
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from tqdm.auto import tqdm

    bar = tqdm(
        total=len(defenses) * len(seeds) * len(roster),
        desc="attack",
        unit="episode",
        disable=not progress,
    )
    tasks = [
        (defense, player, seed, rounds, None if bank is None else str(bank), warmup)
        for defense in defenses
        for seed in seeds
        for player in roster
    ]
    torch_players = any(
        p.kind == "learned" and p.algorithm not in SEARCH_ALGORITHMS for p in roster
    )
    try:
        with WorkerPool(workers, _one_torch_thread if torch_players else None) as pool:
            episodes = pool.map(_play_task, tasks, on_result=lambda: bar.update(1))
    finally:
        STARTS.clear()  # the starts this process kept (with one worker): not kept past the run
    bar.close()
    rows, played = [], {}
    for i, (defense, player, seed, *_rest) in enumerate(tasks):
        honest = episodes[i - i % len(roster)]  # each (defense, seed) starts with honest
        rows.append(measure(episodes[i], honest, weights, player, defense, seed))
        if player.acts:
            for name, ep in by_target(player, episodes[i]):
                played.setdefault(name, []).append(ep)
    actions = {n: action_stats(eps) for n, eps in played.items() if eps}
    summary = summarize(rows, actions)
    summary["config"] = {
        "defenses": list(defenses),
        "target": ",".join(target),
        "seeds": list(seeds),
        "rounds": rounds,
        "warmup": warmup,
        "steps": n_steps,
        "models": [_relative(m, out) for m in models],
        "weights": weights.__dict__,
    }
    _write(out / "results.csv", _csv(rows))
    _write(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    from eval.attack import plots

    plots.plot_all(rows, summary, played, out)
    _write(out / "report.md", report(summary))
    return summary


def _play_task(task: tuple) -> Episode:
    return play_episode(*task)


def _one_torch_thread() -> None:
    """Worker initializer with SB3 players: one torch thread per process (2 cores, 2 workers)."""
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(1)


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RESULT_FIELDS)
    w.writeheader()
    for r in rows:
        w.writerow({k: "" if r[k] is None else r[k] for k in RESULT_FIELDS})
    return buf.getvalue()


def _write(path: Path, text: str) -> None:
    atomic_write_text(path, text)


def _relative(model: str | Path, out: Path) -> str:
    """``model``'s path relative to the output folder (the folder can move with its models)."""
    return Path(os.path.relpath(Path(model).absolute(), out.absolute())).as_posix()


__all__ = ["DEFAULT_ROUNDS", "DEFAULT_SEEDS", "DEFENSES", "run_attack"]
