"""Environment throughput: rounds/s (bank and live) vs raw highway-env.

Measured with defense="none" (the JPDA/UKF fusion of every report, no trust) and with
defense="plain" (gated information fusion, the foundation's own), bank and live.

Prints JSON. Raw highway-env is ``intersection-v0`` with policy frequency 1 (one step = 1 s of
simulated time, like one round), reset on termination as a user would. Peak RSS is the
process's maximum resident set size.

    python benchmarks/bench_env.py [--rounds 200]
"""

from __future__ import annotations

import argparse
import json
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


def conclave_rounds(scene: str, rounds: int, bank: Path | None, defense: str = "none") -> dict:
    import conclave_env

    kwargs = {"bank": bank} if bank else {}
    env = conclave_env.parallel_env(scene=scene, defense=defense, max_rounds=rounds + 1, **kwargs)
    env.reset(seed=0)
    zeros = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    vehicles = []
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        env.step(zeros)
        times.append(time.perf_counter() - t)
        vehicles.append(int(env.unwrapped.pending_round.window.valid[-1].sum()))
    total = sum(times)
    return {
        "rounds_per_s": rounds / total,
        "ms_per_round_mean": 1000 * total / rounds,
        "ms_per_round_median": 1000 * float(np.median(times)),
        "mean_vehicles": float(np.mean(vehicles)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=200)
    parser.add_argument("--raw-steps", type=int, default=200)
    parser.add_argument(
        "--bank", type=Path, default=None, help="bank folder (default bank if omitted)"
    )
    args = parser.parse_args()
    raw = raw_highway(args.raw_steps)
    bank = conclave_rounds("bank", args.rounds, args.bank)
    bank_plain = conclave_rounds("bank", args.rounds, args.bank, "plain")
    live = conclave_rounds("live", min(args.rounds, 100), args.bank)
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    out = {
        "raw_highway_env": raw,
        "bank": bank,
        "bank_plain": bank_plain,
        "live": live,
        "bank_speedup_vs_raw": bank["rounds_per_s"] / raw["steps_per_s"],
        "bank_plain_speedup_vs_raw": bank_plain["rounds_per_s"] / raw["steps_per_s"],
        "live_time_ratio_vs_raw": live["ms_per_round_mean"] / raw["ms_per_sim_s"],
        "live_time_ratio_per_vehicle": (live["ms_per_round_mean"] / live["mean_vehicles"])
        / (raw["ms_per_sim_s"] / raw["mean_vehicles"]),
        "targets": {"bank_speedup_vs_raw": ">= 20", "live_time_ratio_vs_raw": "<= 1.3"},
        "peak_rss_mb": peak_kb / 1024,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
