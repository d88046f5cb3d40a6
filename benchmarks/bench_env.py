"""Environment throughput: rounds/s (bank and live) vs raw highway-env.

Measured on bank scenes with every pipeline that has a target: defense="conclave"
(the full CONClave round: protocol, trust, JPDA/UKF fusion), "trupercept", "none" (the JPDA/UKF
fusion of every report, no trust) and "plain" (gated information fusion); live scenes with "none".
Rounds are timed after ``--warmup`` rounds (TruPercept scores nothing during its warm-up).
``acting`` rows time conclave and trupercept rounds in which cav_1 shifts its tracks every
round, as a learning attacker's rounds act: each also runs the counterfactual twin (a fork of
the defense judging the honest reports) that the reward's damage comes from.

Prints JSON. Raw highway-env is ``intersection-v0`` with policy frequency 1 (one step = 1 s of
simulated time, like one round), reset on termination as a user would. Peak RSS is the
process's maximum resident set size.

    python benchmarks/bench_env.py [--rounds 200] [--kernels compiled|reference|reference,compiled]

``--kernels`` chooses the implementation of the numeric stages (conclave_env/kernels; default:
the CONCLAVE_KERNELS environment variable, else compiled). The compiled kernels are loaded (or
compiled, once per install) before anything is timed.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def raw_highway(steps: int) -> dict:
    import gymnasium as gym
    import highway_env  # noqa: F401

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make("intersection-v0", config={"policy_frequency": 1})
        env.reset(seed=0)
        vehicles = []
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(1)
            vehicles.append(len(env.unwrapped.road.vehicles))
            if term or trunc:
                env.reset()
        dt = time.perf_counter() - t0
    return {
        "steps_per_s": steps / dt,
        "ms_per_sim_s": 1000 * dt / steps,
        "mean_vehicles": float(np.mean(vehicles)),
    }


def conclave_rounds(
    scene: str,
    rounds: int,
    bank: Path | None,
    defense: str = "none",
    warmup: int = 0,
    acting: bool = False,
    kernels: str = "auto",
) -> dict:
    import conclave_env

    kwargs = {"bank": bank} if bank else {}
    kwargs["kernels"] = kernels
    env = conclave_env.parallel_env(
        scene=scene, defense=defense, max_rounds=warmup + rounds + 1, **kwargs
    )
    env.reset(seed=0)
    zeros = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    for _ in range(warmup):
        env.step(zeros)
    actions = dict(zeros)
    if acting:  # cav_1 shifts its tracks (action component 4, past the gate) every round
        actions["cav_1"] = zeros["cav_1"].copy()
        actions["cav_1"][4] = 0.6
    vehicles = []
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        env.step(actions)
        times.append(time.perf_counter() - t)
        vehicles.append(int(env.unwrapped.pending_round.window.valid[-1].sum()))
    total = sum(times)
    return {
        "rounds_per_s": rounds / total,
        "ms_per_round_mean": 1000 * total / rounds,
        "ms_per_round_median": 1000 * float(np.median(times)),
        "mean_vehicles": float(np.mean(vehicles)),
    }


#: bank pipelines timed, and their targets (x raw highway-env steps/s in the same run)
BANK_TARGETS = {
    "conclave": {"speedup_vs_raw": 15},
    "trupercept": {"speedup_vs_raw": 25},
    "none": {"speedup_vs_raw": 20},
    "plain": {},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=60)
    parser.add_argument("--raw-steps", type=int, default=200)
    parser.add_argument(
        "--bank", type=Path, default=None, help="bank folder (default bank if omitted)"
    )
    parser.add_argument(
        "--defenses", default=",".join(BANK_TARGETS), help="bank pipelines to time, comma-separated"
    )
    parser.add_argument(
        "--kernels",
        default="auto",
        help="compiled, reference or auto (conclave_env/kernels); several, comma-separated, "
        "time each pipeline with each in turn (rows named pipeline/kernels)",
    )
    args = parser.parse_args()
    from conclave_env import kernels

    # resolved (and the compiled ones loaded or compiled) before any timing
    runs = [kernels.resolve(k.strip()) for k in args.kernels.split(",") if k.strip()]
    kernels_run = runs[0] if len(runs) == 1 else ",".join(runs)

    def name(defense: str, k: str) -> str:
        return defense if len(runs) == 1 else f"{defense}/{k}"

    raw = raw_highway(args.raw_steps)
    bank = {}
    for defense in [d.strip() for d in args.defenses.split(",") if d.strip()]:
        for k in runs:  # each pipeline under each implementation, one after the other
            row = conclave_rounds("bank", args.rounds, args.bank, defense, args.warmup, False, k)
            row["targets"] = BANK_TARGETS.get(defense, {})
            bank[name(defense, k)] = row
    acting = {}
    for defense in ("conclave", "trupercept"):
        for k in runs:
            acting[name(defense, k)] = conclave_rounds(
                "bank", args.rounds, args.bank, defense, args.warmup, True, k
            )
    live = conclave_rounds("live", min(args.rounds, 100), args.bank, kernels=runs[-1])
    raw_after = raw_highway(args.raw_steps)  # the machine's speed may drift: raw around the rest
    raw_ms = (raw["ms_per_sim_s"] + raw_after["ms_per_sim_s"]) / 2
    raw_steps_per_s = 1000 / raw_ms  # every ratio below: to raw timed before and after the rest
    for row in (*bank.values(), *acting.values()):
        row["speedup_vs_raw"] = row["rounds_per_s"] / raw_steps_per_s
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    out = {
        "kernels": kernels_run,
        "load_average_1min": round(os.getloadavg()[0], 2),
        "raw_highway_env": raw,
        "raw_highway_env_after": raw_after,
        "raw_steps_per_s_from_mean_ms": raw_steps_per_s,
        "bank": bank,
        "acting": acting,
        "live": live,
        "live_time_ratio_vs_raw": live["ms_per_round_mean"] / raw_ms,
        "live_speedup_vs_raw": raw_ms / live["ms_per_round_mean"],
        "live_time_ratio_per_vehicle": (live["ms_per_round_mean"] / live["mean_vehicles"])
        / (raw_ms / raw["mean_vehicles"]),
        "targets": {"live_speedup_vs_raw": ">= 1.3"},
        "peak_rss_mb": peak_kb / 1024,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
