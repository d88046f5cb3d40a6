"""Scale: the whole defense round (protocol + trust + fusion) at 6-48 participants, 20-100 vehicles.

For each (participants, vehicles) case, a child process generates the rounds' reports
beforehand (the synthetic scene of tests/defense/defense_synth.py: calibrated reports of
vehicles on parallel lanes, CISs at the junction's corners), then times ``Defense.run_round``
of each defense on them: for CONClave that is the real three-party authentication, signatures,
link MACs, Bosco agreement and the trust stage. The child's peak resident memory is the
worker's memory for that case. Growth exponents are least-squares slopes of log(ms per round)
against log(participants) at each vehicle count, and against log(vehicles) at each participant
count.

Rounds before ``--warmup`` are run but not timed (TruPercept scores nothing in its first 25 s).
Participants: 6 = 4 CAVs + 2 CISs, 12 = 8 + 4, 24 = 16 + 8, 48 = 16 + 32 (at most 16 CAVs).
``conclave`` runs the protocol's default fault bound (t the largest with n > 5t: an honest
round with the whole roster present decides in Bosco's one step); ``conclave-tmax`` is CONClave
with t = floor((n - 1) / 3), the most insiders agreement survives, where every round of a
roster above 6 runs t + 1 phase-king phases.

    PYTHONPATH=. python benchmarks/bench_scale.py [--rounds 20] [--warmup 30] [--quick]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

PARTICIPANTS = {6: (4, 2), 12: (8, 4), 24: (16, 8), 48: (16, 32)}
VEHICLES = (20, 50, 100)
DEFENSES = ("conclave", "conclave-tmax", "trupercept")
#: cases that are a registered defense with options: name -> (defense, factory options)
VARIANTS = {"conclave-tmax": ("conclave", {"t": "max"})}


def _case(n: int, vehicles: int, defenses: tuple[str, ...], rounds: int, warmup: int) -> dict:
    """One case in this (child) process: median ms per round of each defense, peak RSS."""
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_trust import synthetic_rounds

    from conclave_env.defense import DEFENSES as REGISTERED
    from conclave_env.defense import RoundInput, make_defense

    n_cavs, n_cis = PARTICIPANTS[n]
    scene, data, tracks = synthetic_rounds(n_cavs, n_cis, vehicles, warmup + rounds)
    out: dict = {"participants": n, "vehicles": vehicles, "mean_tracks_per_report": float(tracks)}
    for name in defenses:
        if name in VARIANTS:
            base, options = VARIANTS[name]
            defense = make_defense(REGISTERED.lookup(base)(scene.config, **options), scene.config)
        else:
            defense = make_defense(name, scene.config)
        defense.reset(scene.participants, np.random.default_rng(1))
        ms = []
        for i, (k, t, reps) in enumerate(data):
            t0 = time.perf_counter()
            verdict = defense.run_round(RoundInput(k, t, reps))
            if i >= warmup:
                ms.append(1e3 * (time.perf_counter() - t0))
        out[name] = {
            "median_ms": round(float(np.median(ms)), 3),
            "p90_ms": round(float(np.percentile(ms, 90)), 3),
            "rejected": sum(v.status == "rejected" for v in verdict.participants.values()),
        }
    out["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    return out


def _slope(x: list[float], y: list[float]) -> float | None:
    if len(x) < 2:
        return None
    return round(float(np.polyfit(np.log(x), np.log(y), 1)[0]), 3)


def exponents(cases: list[dict], defenses: tuple[str, ...]) -> dict:
    """Growth exponents per defense: in participants at each vehicle count, and vice versa."""
    out = {}
    for name in defenses:
        by_v = {
            v: _slope(
                [c["participants"] for c in cases if c["vehicles"] == v],
                [c[name]["median_ms"] for c in cases if c["vehicles"] == v],
            )
            for v in sorted({c["vehicles"] for c in cases})
        }
        by_p = {
            p: _slope(
                [c["vehicles"] for c in cases if c["participants"] == p],
                [c[name]["median_ms"] for c in cases if c["participants"] == p],
            )
            for p in sorted({c["participants"] for c in cases})
        }
        out[name] = {"in_participants_at_vehicles": by_v, "in_vehicles_at_participants": by_p}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20, help="timed rounds per case")
    ap.add_argument("--warmup", type=int, default=30, help="untimed rounds first")
    ap.add_argument("--participants", default="6,12,24,48")
    ap.add_argument("--vehicles", default="20,50,100")
    ap.add_argument("--defenses", default=",".join(DEFENSES))
    ap.add_argument("--quick", action="store_true", help="6 and 12 participants, 20 vehicles")
    args = ap.parse_args()
    parts = [6, 12] if args.quick else [int(p) for p in args.participants.split(",")]
    vehicles = [20] if args.quick else [int(v) for v in args.vehicles.split(",")]
    defenses = tuple(d.strip() for d in args.defenses.split(",") if d.strip())
    rounds, warmup = (5, 26) if args.quick else (args.rounds, args.warmup)
    unknown = [p for p in parts if p not in PARTICIPANTS]
    if unknown:
        ap.error(f"--participants: one of {sorted(PARTICIPANTS)}, got {unknown}")
    cases = []
    ctx = mp.get_context("spawn")  # a fresh worker per case: its peak memory is the case's
    with ctx.Pool(1, maxtasksperchild=1) as pool:
        for n in parts:
            for v in vehicles:
                t0 = time.perf_counter()
                case = pool.apply(_case, (n, v, defenses, rounds, warmup))
                case["wall_s"] = round(time.perf_counter() - t0, 1)
                cases.append(case)
                print(f"# {n} participants, {v} vehicles: {case}", file=sys.stderr, flush=True)
    result = {
        "load_average_1min": round(os.getloadavg()[0], 2),
        "rounds": rounds,
        "warmup": warmup,
        "cases": cases,
        "growth_exponents": exponents(cases, defenses),
        "max_peak_rss_mb": max(c["peak_rss_mb"] for c in cases),
        "targets": {
            "peak_rss_mb": "<= 300",
            "conclave_48_participants_median_ms": "<= 100",
            "growth_exponent_participants": "<= 2",
        },
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
