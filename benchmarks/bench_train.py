"""Training throughput: env steps/s of PPO and SAC, 1 and 2 environments, one attacker and two
colluding attackers (cav_1 + cis_0, one shared policy), and of the cross-entropy search (CEM,
``conclave train``'s default) with 1 and 2 workers, against a defense.

Prints one JSON object per configuration. ``steps_per_s`` counts VecEnv steps (agent steps: a
colluding game round is 2 of them) from training start, updates included, worker start-up
excluded; ``rounds_per_s`` counts game rounds; ``speedup_vs_raw`` is ``rounds_per_s`` over raw
highway-env's steps/s (a raw step is 1 s of traffic, like a round; bench_env.py's
``raw_highway``; ``raw_steps_per_s`` is 1000 over the mean of its ms per step timed just before
and just after the configuration, in the same process). ``vec`` "batched" is one
AttackerVectorEnv in this process (``conclave train --vec batched``), "subproc" one worker
process per environment; for CEM, ``n_envs`` is the search's worker processes and a step is one
game round of a candidate's episode (its honest warm-up, played once per episode seed and
copied, not counted), over the search's own wall time (``training.json``). One torch thread
per process. The machine's load average is printed
with each run: on a shared machine, compare runs of similar load.

    python benchmarks/bench_train.py [--timesteps 1024] [--defense conclave] [--bank DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_env import raw_highway  # noqa: E402

CONFIGS = [
    ("PPO", 1, "cav_1", "dummy"),
    ("PPO", 2, "cav_1", "subproc"),
    ("PPO", 2, "cav_1", "batched"),
    ("PPO", 1, "cav_1,cis_0", "dummy"),
    ("PPO", 2, "cav_1,cis_0", "dummy"),
    ("SAC", 1, "cav_1", "dummy"),
    ("SAC", 2, "cav_1", "subproc"),
    ("SAC", 1, "cav_1,cis_0", "dummy"),
    ("SAC", 2, "cav_1,cis_0", "dummy"),
    ("CEM", 1, "cav_1", "search"),
    ("CEM", 2, "cav_1", "search"),
]


def _search(args, n_workers: int, out: str) -> Path:
    """A small cross-entropy search (2 iterations x 8 candidates x 1 episode, warm-up 30)."""
    from training.search import search_attacker

    model = search_attacker(
        defense=args.defense,
        attacker="cav_1",
        iterations=2,
        population=8,
        episodes=1,
        out=out,
        bank=args.bank,
        max_rounds=args.max_rounds,
        workers=n_workers,
        progress=False,
        tensorboard=False,
        warmup_rounds=30,
    )
    return Path(model)


def main() -> None:
    from training.train import train_attacker

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--timesteps", type=int, default=1024)
    p.add_argument("--defense", default="conclave")
    p.add_argument("--bank", default=None)
    p.add_argument("--max-rounds", type=int, default=100)
    p.add_argument("--only", default=None, help="e.g. PPO, SAC or CEM")
    p.add_argument(
        "--vec",
        default=None,
        help="only one attacker's runs of this vec kind (dummy, subproc, batched)",
    )
    p.add_argument("--raw-steps", type=int, default=100, help="raw highway-env steps per timing")
    args = p.parse_args()
    for algorithm, n_envs, attackers, vec in CONFIGS:
        if args.only and algorithm != args.only:
            continue
        if args.vec and (vec != args.vec or "," in attackers):  # one attacker's vec kinds
            continue
        if algorithm == "CEM":
            with tempfile.TemporaryDirectory() as out:
                load = os.getloadavg()[0]
                raw_before = raw_highway(args.raw_steps)["ms_per_sim_s"]
                t0 = time.perf_counter()
                model = _search(args, n_envs, out)
                wall = time.perf_counter() - t0
                raw_ms = (raw_before + raw_highway(args.raw_steps)["ms_per_sim_s"]) / 2
                meta = json.loads((model.parent / "training.json").read_text())
                print(
                    json.dumps(
                        {
                            "algorithm": "CEM",
                            "n_envs": n_envs,
                            "attackers": attackers,
                            "vec": vec,
                            "defense": args.defense,
                            "timesteps": meta["timesteps_done"],
                            "steps_per_s": meta["steps_per_s"],
                            "rounds_per_s": meta["steps_per_s"],
                            "raw_steps_per_s": round(1000 / raw_ms, 2),
                            "speedup_vs_raw": round(meta["steps_per_s"] * raw_ms / 1000, 2),
                            "wall_s_total": round(wall, 1),
                            "load_avg_1min_start": round(load, 2),
                            "load_avg_1min_end": round(os.getloadavg()[0], 2),
                        }
                    ),
                    flush=True,
                )
            continue
        with tempfile.TemporaryDirectory() as out:
            load = os.getloadavg()[0]
            raw_before = raw_highway(args.raw_steps)["ms_per_sim_s"]
            t0 = time.perf_counter()
            algo = {"n_steps": 256} if algorithm == "PPO" else {"learning_starts": 100}
            model = train_attacker(
                defense=args.defense,
                attacker=attackers,
                algorithm=algorithm,
                timesteps=args.timesteps,
                n_envs=n_envs,
                vec=vec,
                out=out,
                bank=args.bank,
                max_rounds=args.max_rounds,
                progress=False,
                eval_every=0,
                tensorboard=False,
                algo_kwargs=algo,
            )
            wall = time.perf_counter() - t0
            raw_ms = (raw_before + raw_highway(args.raw_steps)["ms_per_sim_s"]) / 2
            meta = json.loads((Path(model).parent / "training.json").read_text())
            k = len(attackers.split(","))
            print(
                json.dumps(
                    {
                        "algorithm": algorithm,
                        "n_envs": n_envs,
                        "attackers": attackers,
                        "vec": vec if k == 1 else "collusion",
                        "defense": args.defense,
                        "timesteps": meta["timesteps_done"],
                        "steps_per_s": meta["steps_per_s"],
                        "rounds_per_s": round(meta["steps_per_s"] / k, 2),
                        "raw_steps_per_s": round(1000 / raw_ms, 2),
                        "speedup_vs_raw": round(meta["steps_per_s"] / k * raw_ms / 1000, 2),
                        "wall_s_total": round(wall, 1),
                        "load_avg_1min_start": round(load, 2),
                        "load_avg_1min_end": round(os.getloadavg()[0], 2),
                    }
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
