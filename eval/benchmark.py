"""``conclave benchmark``: every defense against faults and learned attackers, at its cost.

One folder answers "which defense is most robust, to what, at what cost", composed of the
project's own parts, each run once per defense on the same scenes and seeds:

1. ``campaign/``: the detection campaign (eval/campaign.py, ``conclave eval``; the quick or the
   paper protocol): per-class detection, mean time to detection, false alarms fault-free and
   under a fault.
Every attacker part runs once per target of the spec (``targets``: a participant such as
``cav_1``, a CIS, or colluders joined by ``+`` such as ``cav_1+cav_2``), in a folder of its own.

2. ``search/<defense>/<target>/<family>/``: learned attackers found against that defense by the
   cross-entropy search (training/search.py) within the preset's budget, one per policy
   family, by default every registered one (agents/families.py): ``linear`` (open loop: reads
   only the round progress, agents/linear.py), ``adaptive`` (reads what the defense
   publishes, agents/adaptive.py) and any plug-in's. The full preset adds
   PPO (``rl/<defense>/<target>/``, training.train_attacker).
3. ``attack/<defense>/<target>/``: attack discovery (eval/attack/, ``conclave attack``) on held-out
   episode seeds: honest, random, every fault and scripted attacker, and that defense's
   learned attackers, each measured as damage before the first detection, mean damage per
   round, caught fraction and time to first detection.
4. ``cost.json``: rounds per second of each defense (an honest episode on the same bank,
   timed in this process one defense after the other), with raw highway-env's steps per
   second measured alongside (the ratio, as benchmarks/bench_env.py reports it).

Then ``leaderboard.json`` / ``leaderboard.md`` (one row per defense and target), the plots
(``detection.png``: per-class detection per defense; ``pareto.png``: damage against caught
fraction, every defense's Pareto front on one figure; ``adaptivity.png``: what adaptivity buys)
and ``benchmark.json`` (the spec, the command, every seed, the parts' wall and CPU time).

Every part is a pure function of the spec: a job's result depends on its defense, target,
family and seeds only, so the folder is the same with 1 worker, N workers or Ray (tested; the cost's
timings aside). ``resume``: parts whose ``done.json`` matches the spec are not recomputed,
and the campaign resumes test by test.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from conclave_env.errors import ConfigError
from conclave_env.io import atomic_write_text

PARTS = ("campaign", "search", "rl", "attack", "cost")
BENCHMARK_JSON = "benchmark.json"
DONE_JSON = "done.json"
COST_JSON = "cost.json"
#: untimed honest rounds before the cost is timed (TruPercept scores nobody in its first 25 s)
COST_WARMUP = 30

#: the full preset's targets: a CAV (cav_1), a CIS (cis_0, the first roadside unit; both are
#: camera-only), the CAV that leaves the junction first (cav_3: on the default bank it reaches
#: its exit first on every held-out seed 0-4, at rounds 11-21, tied with cav_1 on seed 4, and
#: most often: 5-7 times in 160 rounds; a CAV that leaves re-enters on another approach as the
#: same participant) and a colluding pair
FULL_TARGETS = ("cav_1", "cis_0", "cav_3", "cav_1+cav_2")

#: what each preset runs; ``BenchmarkSpec.create`` takes any of these keys as an override
PRESETS: dict[str, dict[str, Any]] = {
    # budgeted for 10 minutes on two cores (docs/results/benchmark/quick: the measured times)
    "quick": {
        "protocol": "quick",
        "runs": 1,
        "targets": ("cav_1",),
        "attack_seeds": (0, 1),
        "attack_rounds": 30,
        "warmup": 20,
        "steps": 1,
        "families": None,  # every registered family (agents/families.py)
        "iterations": 3,
        "population": 8,
        "episodes": 1,
        "rl_timesteps": 0,
        "rl_algorithm": "PPO",
        "cost_rounds": 40,
    },
    # the paper-scale answer: the paper's protocol, four targets, five held-out seeds of 100
    # attacked rounds, a 6 x 12 x 2 search and 20,000 PPO steps per defense and target; budgeted
    # for about 80 minutes on two cores with conclave, trupercept and none
    # (docs/results/benchmark/full: the measured times)
    "full": {
        "protocol": "paper",
        "runs": None,
        "targets": FULL_TARGETS,
        "attack_seeds": (0, 1, 2, 3, 4),
        "attack_rounds": 100,
        "warmup": 60,
        "steps": 3,
        "families": None,  # every registered family (agents/families.py)
        "iterations": 6,
        "population": 12,
        "episodes": 2,
        "rl_timesteps": 20_000,
        "rl_algorithm": "PPO",
        "cost_rounds": 200,
    },
}


def default_defenses() -> tuple[str, ...]:
    """Every registered defense (conclave, trupercept, none, plain, the documented variants
    and any plug-in's), in registration order."""
    from conclave_env.defense import DEFENSES

    return tuple(DEFENSES)


def default_families() -> tuple[str, ...]:
    """Every registered policy family (agents/families.py): linear, adaptive, any plug-in's."""
    from agents.families import family_names

    return family_names()


def parse_target_specs(value: str | Sequence[str]) -> tuple[str, ...]:
    """The benchmark's targets from "cav_1,cis_0,cav_1+cav_2" or a sequence of such specs: each
    a participant, or colluders joined by ``+``; ConfigError naming ``targets`` if one is
    unknown, empty or repeated."""
    from conclave_env.config import ScenarioConfig
    from eval.attack import parse_targets

    items = value.split(",") if isinstance(value, str) else value
    if isinstance(items, bytes) or not isinstance(items, Sequence) or not items:
        raise ConfigError("targets", f"must name participants, got {value!r}")
    known = ScenarioConfig.create().agent_names
    out = []
    for item in items:
        if not isinstance(item, str):
            raise ConfigError("targets", f"a target is a participant's name, got {item!r}")
        try:
            names = parse_targets(item.split("+"))
        except ConfigError as exc:
            raise ConfigError("targets", exc.message) from None
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ConfigError("targets", f"unknown participants {unknown} (known: {known})")
        out.append("+".join(names))
    if len(set(out)) != len(out):
        raise ConfigError("targets", f"a target is listed twice: {out}")
    return tuple(out)


def attackers_of(target: str) -> tuple[str, ...]:
    """The participants a target spec names ("cav_1+cav_2": both, colluding)."""
    return tuple(target.split("+"))


def _int(field: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(field, f"must be an integer >= {low}, got {value!r}")
    return value


@dataclass(frozen=True)
class BenchmarkSpec:
    """What a benchmark runs. Build with ``BenchmarkSpec.create``, which validates everything."""

    preset: str
    defenses: tuple[str, ...]
    seed: int
    protocol: str
    runs: int | None
    targets: tuple[str, ...]
    attack_seeds: tuple[int, ...]
    attack_rounds: int
    warmup: int
    steps: int
    families: tuple[str, ...]
    iterations: int
    population: int
    episodes: int
    rl_timesteps: int
    cost_rounds: int
    faults: tuple[str, ...] | None = None
    start_range: tuple[int, int] | None = None
    #: ``CampaignSpec.create``'s severities override (tests: a few steps)
    severities: dict = field(default_factory=dict)
    #: the RL attacker's algorithm: "PPO" or "RecurrentPPO" (an LSTM policy)
    rl_algorithm: str = "PPO"

    @staticmethod
    def create(
        preset: str = "quick", defenses: Sequence[str] | None = None, seed: int = 0, **overrides
    ) -> BenchmarkSpec:
        """The preset's spec with ``overrides`` (any key of ``PRESETS[preset]``, ``faults``,
        ``start_range``, ``severities``); ConfigError names the first bad field."""
        if preset not in PRESETS:
            raise ConfigError("preset", f"must be one of {sorted(PRESETS)}, got {preset!r}")
        from conclave_env.defense import DEFENSES

        known = list(DEFENSES)
        defenses = default_defenses() if defenses is None else tuple(defenses)
        if not defenses:
            raise ConfigError("defenses", "no defenses given")
        for d in defenses:
            if d not in known:
                raise ConfigError("defenses", f"unknown defense {d!r} (known: {', '.join(known)})")
        if len(set(defenses)) != len(defenses):
            raise ConfigError("defenses", "a defense is listed twice")
        _int("seed", seed, 0)
        allowed = set(PRESETS[preset]) | {"faults", "start_range", "severities"}
        for key in overrides:
            if key not in allowed:
                raise ConfigError(key, f"not a benchmark setting (known: {', '.join(allowed)})")
        values = {**PRESETS[preset], **overrides}
        for key in ("attack_rounds", "iterations", "episodes", "cost_rounds", "steps"):
            _int(key, values[key], 2 if key == "attack_rounds" else 1)
        _int("population", values["population"], 2)
        for key in ("warmup", "rl_timesteps"):
            _int(key, values[key], 0)
        if values["rl_algorithm"] not in ("PPO", "RecurrentPPO"):
            raise ConfigError(
                "rl_algorithm", f"PPO or RecurrentPPO, got {values['rl_algorithm']!r}"
            )
        seeds = values["attack_seeds"]
        if (
            isinstance(seeds, str | bytes)
            or not seeds
            or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds)
        ):
            raise ConfigError("attack_seeds", f"must be non-negative integers, got {seeds!r}")
        families = values["families"]
        known_families = default_families()
        families = known_families if families is None else tuple(families)
        if not families or len(set(families)) != len(families):
            raise ConfigError("families", f"need distinct policy families, got {families!r}")
        for f in families:
            if f not in known_families:
                raise ConfigError("families", f"unknown family {f!r} (known: {known_families})")
        targets = parse_target_specs(values["targets"])
        spec = BenchmarkSpec(
            preset=preset,
            defenses=defenses,
            seed=seed,
            protocol=values["protocol"],
            runs=values["runs"],
            targets=targets,
            attack_seeds=tuple(seeds),
            attack_rounds=values["attack_rounds"],
            warmup=values["warmup"],
            steps=values["steps"],
            families=families,
            iterations=values["iterations"],
            population=values["population"],
            episodes=values["episodes"],
            rl_timesteps=values["rl_timesteps"],
            cost_rounds=values["cost_rounds"],
            faults=None if values.get("faults") is None else tuple(values["faults"]),
            start_range=None
            if values.get("start_range") is None
            else tuple(int(x) for x in values["start_range"]),
            severities=dict(values.get("severities") or {}),
            rl_algorithm=values["rl_algorithm"],
        )
        spec.campaign_spec()  # the campaign's own checks (faults, protocol, runs, start range)
        return spec

    def campaign_spec(self):
        """The detection campaign's spec (eval/spec.py)."""
        from eval.spec import CampaignSpec

        return CampaignSpec.create(
            self.protocol,
            faults=None if self.faults is None else list(self.faults),
            defenses=list(self.defenses),
            runs=self.runs,
            seed=self.seed,
            severities={k: list(v) for k, v in self.severities.items()} or None,
            start_range=self.start_range,
        )

    def to_json(self) -> dict:
        return asdict(self)

    def fingerprint(self) -> str:
        """Identifies the benchmark: a folder resumes only the benchmark it was started with."""
        text = json.dumps(self.to_json(), sort_keys=True, default=list)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def search_seeds(self) -> dict[str, Any]:
        """The episode seeds the search trains on (training/search.py): never a held-out one."""
        from training.search import TRAIN_SEED_BASE

        first = TRAIN_SEED_BASE + 10_000 * self.seed
        return {"first": first, "last": first + self.iterations * self.episodes - 1}


# ------------------------------------------------------------------------------ jobs
def _cpu_s() -> float:
    """CPU seconds of this process and of its ended children (worker pools)."""
    own = time.process_time()
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own + kids.ru_utime + kids.ru_stime


def _done(folder: Path, key: dict) -> bool:
    """Whether ``folder``'s part finished for this spec (its done.json names the spec)."""
    try:
        return json.loads((folder / DONE_JSON).read_text()).get("fingerprint") == key["fingerprint"]
    except (OSError, ValueError, AttributeError):
        return False


def _finish(out: str, key: dict | None, result: dict) -> dict:
    """Mark a job's folder finished (done.json: the spec's fingerprint, the job's times, its
    model's file name); returns ``result``."""
    if key is not None:
        entry = {k: round(v, 2) for k, v in result.items() if isinstance(v, float)}
        if "model" in result:
            entry["model"] = Path(result["model"]).name
        text = json.dumps({**key, **entry}, indent=1, sort_keys=True) + "\n"
        atomic_write_text(Path(out) / DONE_JSON, text)
    return result


def search_job(
    out: str,
    defense: str,
    target: str,
    family: str,
    spec: dict,
    bank: str | None,
    key: dict | None = None,
) -> dict[str, Any]:
    """One cross-entropy search of ``family`` for ``target`` against ``defense`` (one
    process): model.json; with ``key``, done.json marks the folder finished as soon as it is."""
    from training.search import search_attacker

    folder = Path(out)
    if folder.exists():
        shutil.rmtree(folder)  # an unfinished search starts again: its files are rewritten
    t0, c0 = time.perf_counter(), time.process_time()
    model = search_attacker(
        defense,
        attackers_of(target),
        iterations=spec["iterations"],
        population=spec["population"],
        episodes=spec["episodes"],
        seed=spec["seed"],
        out=folder,
        bank=bank,
        max_rounds=spec["attack_rounds"],
        workers=1,
        progress=False,
        tensorboard=False,
        family=family,
        warmup_rounds=spec["warmup"],
    )
    times = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    return _finish(out, key, {"model": str(model), **times})


def rl_job(
    out: str, defense: str, target: str, spec: dict, bank: str | None, key: dict | None = None
) -> dict[str, Any]:
    """PPO for ``target`` against ``defense`` for the spec's timesteps (the full preset):
    model.zip."""
    t0, c0 = time.perf_counter(), time.process_time()
    model = _train_rl(Path(out), defense, attackers_of(target), spec, bank)
    times = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    return _finish(out, key, {"model": str(model), **times})


def _train_rl(
    out: Path, defense: str, attackers: tuple[str, ...], spec: dict, bank: str | None
) -> Path:
    """The RL attacker of one job: PPO with one shared policy for ``attackers``."""
    from training import train_attacker

    return train_attacker(
        defense=defense,
        attacker=attackers,
        algorithm=spec.get("rl_algorithm", "PPO"),
        timesteps=spec["rl_timesteps"],
        seed=spec["seed"],
        out=out,
        bank=bank,
        max_rounds=spec["attack_rounds"],
        progress=False,
        tensorboard=False,
        torch_threads=1,
        warmup_rounds=spec["warmup"],
    )


def attack_job(
    out: str,
    defense: str,
    target: str,
    models: list[str],
    spec: dict,
    bank: str | None,
    key: dict | None = None,
) -> dict[str, Any]:
    """Attack discovery of ``target`` against ``defense`` on the held-out seeds, its learned
    models in."""
    from eval.attack import run_attack

    t0, c0 = time.perf_counter(), time.process_time()
    run_attack(
        out,
        defenses=[defense],
        target=attackers_of(target),
        faults=None if spec["faults"] is None else list(spec["faults"]),
        n_steps=spec["steps"],
        seeds=list(spec["attack_seeds"]),
        rounds=spec["attack_rounds"],
        warmup=spec["warmup"],
        models=models,
        bank=bank,
        progress=False,
        workers=1,
    )
    return _finish(
        out, key, {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    )


def _call(job: tuple[Callable, tuple]) -> Any:
    fn, args = job
    return fn(*args)


def run_jobs(
    jobs: list[tuple[Callable, tuple]],
    workers: int,
    backend: str,
    address: str | None,
    desc: str,
    progress: bool,
) -> list[Any]:
    """Results of ``fn(*args)`` per job, in the jobs' order: in this process (1 worker), in a
    pool of ``workers`` processes, or as Ray tasks. Each job is a pure function of its
    arguments, so the backend and the number of workers change only the time taken."""
    if not jobs:
        return []
    from tqdm.auto import tqdm

    bar = tqdm(total=len(jobs), desc=desc, unit="job", disable=not progress)
    try:
        if backend == "ray":
            ray = _ray(address)
            remote = ray.remote(_call)
            refs = [remote.remote(job) for job in jobs]
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                bar.update(len(done))
            return ray.get(refs)
        from conclave_env.workers import WorkerPool

        with WorkerPool(min(workers, len(jobs))) as pool:
            return pool.map(_call, jobs, on_result=lambda: bar.update(1))
    finally:
        bar.close()


def _ray(address: str | None):
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "backend", "Ray is not installed: pip install 'conclave-env[ray]'"
        ) from None
    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    return ray


# ------------------------------------------------------------------------------ the cost
def measure_cost(
    defenses: Sequence[str], rounds: int, warmup: int, bank: str | None, progress: bool
) -> dict[str, Any]:
    """Rounds per second (wall and CPU) of an honest episode under each defense, after
    ``warmup`` untimed rounds, one defense after the other in this process; and raw
    highway-env's steps per second in the same run (``intersection-v0``, one step = 1 s)."""
    import warnings

    from tqdm.auto import tqdm

    import conclave_env

    out: dict[str, Any] = {"rounds": rounds, "warmup": warmup, "defenses": {}}
    for defense in tqdm(defenses, desc="cost", unit="defense", disable=not progress):
        env = conclave_env.parallel_env(defense=defense, bank=bank, max_rounds=warmup + rounds + 1)
        env.reset(seed=0)
        zeros = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.possible_agents}
        for _ in range(warmup):
            env.step(zeros)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(rounds):
            env.step(zeros)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        env.close()
        out["defenses"][defense] = {
            "rounds_per_s": rounds / wall,
            "rounds_per_cpu_s": rounds / cpu if cpu > 0 else None,
        }
    try:
        import gymnasium as gym
        import highway_env  # noqa: F401

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            raw = gym.make("intersection-v0", config={"policy_frequency": 1})
            raw.reset(seed=0)
            for _ in range(5):  # untimed, as the defenses' first rounds are
                raw.step(1)
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(rounds):
                *_, term, trunc, _ = raw.step(1)
                if term or trunc:
                    raw.reset()
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            raw.close()
        out["raw_highway"] = {"steps_per_s": rounds / wall, "steps_per_cpu_s": rounds / cpu}
    except ImportError:
        out["raw_highway"] = None
    return out


# ------------------------------------------------------------------------------ the run
def _check_run(workers: Any, backend: str, address: str | None) -> None:
    if backend not in ("local", "ray"):
        raise ConfigError("backend", f"must be 'local' or 'ray', got {backend!r}")
    if address is not None and backend != "ray":
        raise ConfigError("address", "--address goes with --backend ray")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("workers", f"must be a positive integer, got {workers!r}")


def _open(out: Path, spec: BenchmarkSpec, resume: bool) -> dict:
    """The record of the benchmark ``out`` holds (resumed), or {} for a new one."""
    path = out / BENCHMARK_JSON
    if path.exists():
        if not resume:
            raise ConfigError(
                "out", f"{out} already holds a benchmark: use --resume or another --out"
            )
        try:
            old = json.loads(path.read_text())
        except ValueError:
            old = {}
        if old.get("fingerprint") != spec.fingerprint():
            raise ConfigError("resume", f"{out} holds another benchmark (different spec)")
        return old
    if out.exists() and any(out.iterdir()) and not resume:
        raise ConfigError("out", f"{out} is not empty and holds no benchmark: use another --out")
    return {}


def run_benchmark(
    spec: BenchmarkSpec,
    out: str | Path,
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    resume: bool = False,
    bank: str | Path | None = None,
    progress: bool = True,
    command: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Run every unfinished part of ``spec`` into ``out``; returns leaderboard.json's content."""
    from eval.benchmark_report import write_leaderboard
    from eval.campaign import run_campaign

    workers = (os.cpu_count() or 1) if workers is None else workers
    _check_run(workers, backend, address)
    out = Path(out)
    old = _open(out, spec, resume)
    parts = old.get("parts", {})
    from conclave_env.scene.bank import SceneBank

    if bank is None:
        bank = SceneBank.default(show_progress=progress).folder
    SceneBank(Path(bank))  # a folder that is no scene bank: ConfigError before any work
    out.mkdir(parents=True, exist_ok=True)
    bank_s = str(bank)
    key = {"fingerprint": spec.fingerprint()}
    sj = spec.to_json()
    record = {
        "fingerprint": spec.fingerprint(),
        "spec": sj,
        # every command that ran into the folder, the first one first (then its resumes)
        "commands": old.get("commands", [old["command"]] if "command" in old else [])
        + [list(command) if command is not None else None],
        "bank": bank_s,
        "seeds": _seeds(spec),
        "parts": parts,
    }

    def timed(name: str, fn: Callable[[], Any], work: bool = True) -> Any:
        """Run a part; record its wall and CPU time when it had work (a resumed part that
        had none keeps the times of the run that did it). CPU: this process and its ended
        worker processes; Ray's workers are not this process's children and not counted."""
        t0, c0 = time.perf_counter(), _cpu_s()
        result = fn()
        if not work:
            return result
        entry = {"wall_s": round(time.perf_counter() - t0, 2), "cpu_s": round(_cpu_s() - c0, 2)}
        entry.update(workers=workers, backend=backend)
        parts[name] = entry
        atomic_write_text(out / BENCHMARK_JSON, json.dumps(record, indent=1) + "\n")
        return result

    atomic_write_text(out / BENCHMARK_JSON, json.dumps(record, indent=1) + "\n")
    # 1. the detection campaign (resumes test by test)
    cs = spec.campaign_spec()
    timed(
        "campaign",
        lambda: run_campaign(
            cs,
            out / "campaign",
            workers=workers,
            backend=backend,
            address=address,
            resume=True,
            bank=bank,
            progress=progress,
        ),
        work=_campaign_todo(out / "campaign", cs),
    )
    # 2. the searches, one job per (defense, target, family); PPO in the full preset
    search_jobs = []
    for d in spec.defenses:
        for t in spec.targets:
            for f in spec.families:
                folder = part_dir(out, "search", d, t) / f
                if not _done(folder, key):
                    search_jobs.append((search_job, (str(folder), d, t, f, sj, bank_s, key)))

    def searches():
        run_jobs(search_jobs, workers, backend, address, "search", progress)

    timed("search", searches, work=bool(search_jobs))
    if spec.rl_timesteps:
        rl_jobs = []
        for d in spec.defenses:
            for t in spec.targets:
                folder = part_dir(out, "rl", d, t)
                if not _done(folder, key):
                    rl_jobs.append((rl_job, (str(folder), d, t, sj, bank_s, key)))

        def rls():
            run_jobs(rl_jobs, workers, backend, address, "rl", progress)

        timed("rl", rls, work=bool(rl_jobs))
    # 3. attack discovery per defense and target, its learned attackers in, on held-out seeds
    attack_jobs = []
    for d in spec.defenses:
        for t in spec.targets:
            folder = part_dir(out, "attack", d, t)
            models = [str(part_dir(out, "search", d, t) / f / "model.json") for f in spec.families]
            models += [str(part_dir(out, "rl", d, t) / "model.zip")] if spec.rl_timesteps else []
            if not _done(folder, key):
                attack_jobs.append((attack_job, (str(folder), d, t, models, sj, bank_s, key)))

    def attacks_():
        run_jobs(attack_jobs, workers, backend, address, "attack", progress)

    timed("attack", attacks_, work=bool(attack_jobs))
    # 4. the cost, in this process, one defense after the other
    if not (out / COST_JSON).exists() or "cost" not in parts:
        cost = timed(
            "cost",
            lambda: measure_cost(spec.defenses, spec.cost_rounds, COST_WARMUP, bank_s, progress),
        )
        atomic_write_text(out / COST_JSON, json.dumps(cost, indent=1) + "\n")
    board = write_leaderboard(out, spec)
    atomic_write_text(out / BENCHMARK_JSON, json.dumps(record, indent=1) + "\n")
    return board


def part_dir(out: Path, part: str, defense: str, target: str) -> Path:
    """The folder of one job of an attacker part: ``<part>/<defense>/<target>``."""
    return Path(out) / part / defense / target


def _campaign_todo(folder: Path, cs) -> bool:
    """Whether the campaign in ``folder`` has tests left to run."""
    from eval.store import load_rows

    done = {r["test_id"] for r in load_rows(folder)} if (folder / "results.csv").exists() else set()
    return any(t.test_id not in done for t in cs.tests())


def _seeds(spec: BenchmarkSpec) -> dict[str, Any]:
    """Every seed the benchmark uses, by part."""
    cs = spec.campaign_spec()
    plans = [cs.run_plan(r) for r in range(cs.runs)]
    return {
        "campaign": {
            "seed": spec.seed,
            "runs": [
                {"run": r, "episode_seed": s, "fault_start_s": st, "target_order": list(o)}
                for r, (s, st, o) in enumerate(plans)
            ],
        },
        "search_training_episodes": spec.search_seeds(),
        "search_candidates_rng": spec.seed,
        "attack_held_out": list(spec.attack_seeds),
        "cost_episode": 0,
    }


__all__ = [
    "PRESETS",
    "BenchmarkSpec",
    "default_defenses",
    "default_families",
    "parse_target_specs",
    "part_dir",
    "measure_cost",
    "run_benchmark",
    "run_jobs",
]
