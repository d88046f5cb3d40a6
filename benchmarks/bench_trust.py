"""Trust-stage latency per round (fusion + scoring), printed as JSON.

Cases: 6 participants (4 CAVs, 2 CISs) with 12-15 vehicles in view, the target case (at most
2 ms median per round); scaling to 24 participants and 50 vehicles. Stages: CONClave,
TruPercept (re-implementation and original rule), no trust. Reports are generated beforehand by
the synthetic scene of ``tests/defense/defense_synth.py``, so only the trust stage is timed.
Also times the UKF update of one round's hypotheses, vectorized vs filterpy (docs/trust.md).

Wall-clock and thread CPU time are both reported: on a shared machine the CPU time is the
stage's own cost. Run: ``PYTHONPATH=. python benchmarks/bench_trust.py [--rounds N] [--quick]``;
``--bank`` times instead every stage on rounds recorded from the default bank's scenes (6
participants, the environment's own sensing and protocol), the case of the round's targets.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "defense"))

from defense_synth import SyntheticScene  # noqa: E402

from conclave_env.defense.trust_base import NoTrust  # noqa: E402
from conclave_env.defense.trust_conclave import ConclaveTrust  # noqa: E402
from conclave_env.defense.trust_trupercept import TruPerceptTrust  # noqa: E402
from conclave_env.defense.ukf import MerweWeights, ukf_update  # noqa: E402

STAGES = {
    "conclave": ConclaveTrust,
    "trupercept": TruPerceptTrust,
    "trupercept_original": lambda: TruPerceptTrust(rule="original"),
    "none": NoTrust,
}


def synthetic_rounds(n_cavs: int, n_cis: int, n_vehicles: int, rounds: int):
    """The synthetic scene (seed 0) and its first ``rounds`` rounds as (round, time, reports),
    generated beforehand so that only the stage is timed; also the mean tracks per report."""
    scene = SyntheticScene(
        np.random.default_rng(0),
        n_vehicles=n_vehicles,
        n_cavs=n_cavs,
        n_cis=n_cis,
        extent=max(45.0, 3.5 * n_vehicles / 3),
    )
    data = []
    for k in range(rounds):
        data.append((k, scene.time, scene.reports(k)))
        scene.step()
    in_view = np.mean([len(r.tracks) for _, _, reps in data for r in reps.values()])
    return scene, data, float(in_view)


def bench_case(n_cavs: int, n_cis: int, n_vehicles: int, rounds: int, warmup: int) -> dict:
    """Median / p90 milliseconds per round of every stage on one synthetic case."""
    scene, data, in_view = synthetic_rounds(n_cavs, n_cis, n_vehicles, warmup + rounds)
    out = {
        "participants": n_cavs + n_cis,
        "vehicles": n_vehicles,
        "mean_tracks_per_report": round(float(in_view), 2),
    }
    for name, make in STAGES.items():
        stage = make()
        stage.reset(scene.participants, np.random.default_rng(1))
        wall, cpu = [], []
        for i, (k, t, reps) in enumerate(data):
            t0, c0 = time.perf_counter(), time.thread_time()
            outcome = stage.score(k, t, reps)
            if i >= warmup:
                wall.append(time.perf_counter() - t0)
                cpu.append(time.thread_time() - c0)
        ms, cpu_ms = np.array(wall) * 1e3, np.array(cpu) * 1e3
        out[name] = {
            "median_ms": round(float(np.median(ms)), 3),
            "p90_ms": round(float(np.percentile(ms, 90)), 3),
            "median_cpu_ms": round(float(np.median(cpu_ms)), 3),
            "fused_tracks": len(outcome.fused),
        }
    return out


def bench_bank(rounds: int, warmup: int = 60, repeat: int = 3) -> dict:
    """Each stage's score() on the agreed reports of bank-scene rounds (6 participants).

    The reports come from the environment's own pipeline (``scene="bank"``, honest actions,
    CONClave's protocol): they are recorded once, then every stage replays them from a fresh
    reset ``repeat`` times; rounds after ``warmup`` are timed (TruPercept scores nothing
    during its first 25 s). Thread CPU time per round: mean and median over the timed rounds,
    the best of the repeats.
    """
    import conclave_env

    env = conclave_env.parallel_env(scene="bank", defense="conclave", max_rounds=warmup + rounds)
    env.reset(seed=0)
    trust = env.unwrapped.defense.trust
    configured = copy.deepcopy(trust)  # the scenario's own CONClave settings, before round 0
    recorded = []
    score = trust.score

    def record(r, t, reports):
        recorded.append((r, t, dict(reports)))
        return score(r, t, reports)

    trust.score = record
    zeros = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    while env.agents:
        env.step(zeros)
    participants = trust.participants
    stages = dict(STAGES, conclave=lambda: copy.deepcopy(configured))
    out = {"rounds": rounds, "warmup": warmup, "participants": len(participants)}
    for name, make in stages.items():
        best = None
        for _ in range(repeat):
            stage = make()
            stage.reset(participants, np.random.default_rng(1))
            cpu = []
            for i, (k, t, reps) in enumerate(recorded):
                c0 = time.thread_time()
                stage.score(k, t, reps)
                if i >= warmup:
                    cpu.append(time.thread_time() - c0)
            ms = np.array(cpu) * 1e3
            if best is None or ms.mean() < best.mean():
                best = ms
        out[name] = {
            "mean_cpu_ms": round(float(best.mean()), 3),
            "median_cpu_ms": round(float(np.median(best)), 3),
        }
    return out


def bench_ukf(n: int = 80, repeat: int = 50) -> dict:
    """One round's UKF updates (n hypotheses): batched numpy vs a filterpy loop."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    rng = np.random.default_rng(0)
    x = rng.normal(size=(n, 4))
    A = rng.normal(size=(n, 4, 4))
    P = A @ A.transpose(0, 2, 1) + np.eye(4)
    z = rng.normal(size=(n, 2))
    R = np.tile(np.eye(2) * 0.3, (n, 1, 1))
    pts = MerweWeights()
    t0 = time.perf_counter()
    for _ in range(repeat):
        ukf_update(x, P, z, R, pts)
    vec = (time.perf_counter() - t0) / repeat
    sp = MerweScaledSigmaPoints(4, pts.alpha, pts.beta, pts.kappa)
    f = UnscentedKalmanFilter(4, 2, 1.0, hx=lambda s: s[:2], fx=lambda s, dt: s, points=sp)
    t0 = time.perf_counter()
    for _ in range(max(1, repeat // 10)):
        for i in range(n):
            f.x, f.P = x[i].copy(), P[i].copy()
            f.sigmas_f = sp.sigma_points(f.x, f.P)
            f.update(z[i], R=R[i])
    loop = (time.perf_counter() - t0) / max(1, repeat // 10)
    return {
        "hypotheses": n,
        "vectorized_ms": round(vec * 1e3, 3),
        "filterpy_ms": round(loop * 1e3, 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=200)
    ap.add_argument("--quick", action="store_true", help="fewer rounds, for smoke tests")
    ap.add_argument(
        "--bank",
        action="store_true",
        help="only the bank-scene case: every stage on recorded rounds of the default bank",
    )
    args = ap.parse_args()
    if args.bank:
        bank = bench_bank(20 if args.quick else args.rounds)
        print(json.dumps({"load_average_1min": round(os.getloadavg()[0], 2), "bank": bank}))
        return
    rounds = 20 if args.quick else args.rounds
    warmup = 10 if args.quick else 50
    cases = [(4, 2, 18), (8, 4, 24), (16, 8, 50)]
    result = {
        "load_average_1min": round(os.getloadavg()[0], 2),
        "ukf_update": bench_ukf(),
        "cases": [bench_case(c, s, v, rounds, warmup) for c, s, v in cases],
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
