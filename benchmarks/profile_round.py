"""Where a round's time goes: CPU time per stage of bank rounds, printed as JSON.

Each stage's entry point is wrapped with a timer (thread CPU time, so other processes on a
shared machine count less than in wall time); stages nest: ``trust.*`` are parts of ``trust``,
``sensing.*`` of ``sensing``, and ``sense_round`` holds the scene's step and ``sensing``.
``other`` is the rest of ``env.step`` (reports, actions, outcome, records). The crypto floor is
the thread CPU time of the round's Ed25519 signatures and verifications (``crypto_ms_per_round``,
each distinct message signed and verified once, as the protocol caches them), measured the same
way.

    python benchmarks/profile_round.py [--defense conclave] [--kernels compiled] [--rounds 200]
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

T: collections.defaultdict[str, float] = collections.defaultdict(float)
N: collections.defaultdict[str, int] = collections.defaultdict(int)


def _wrap(owner, name: str, label: str) -> None:
    f = getattr(owner, name)

    def timed(*a, **k):
        t = time.thread_time()
        try:
            return f(*a, **k)
        finally:
            T[label] += time.thread_time() - t
            N[label] += 1

    setattr(owner, name, timed)


def instrument() -> None:
    """Wrap every stage's entry point (module attributes, looked up at call time)."""
    from conclave_env.defense import fusion, trust_base, trust_conclave
    from conclave_env.env import parallel
    from conclave_env.protocol import crypto, engine
    from conclave_env.sensing import pipeline

    _wrap(parallel.ConclaveParallelEnv, "step", "step")
    _wrap(parallel.ConclaveParallelEnv, "_sense_round", "sense_round")
    _wrap(parallel.ConclaveParallelEnv, "_current_observations", "observations")
    _wrap(engine.ConclaveProtocol, "run_round", "protocol")
    _wrap(pipeline.SensingPipeline, "run", "sensing")
    _wrap(pipeline.SensingPipeline, "_local_fusion", "sensing.local_fusion")
    _wrap(trust_base.FusionTrustStage, "score", "trust")
    _wrap(trust_base, "build_measurements", "trust.measurements")
    _wrap(trust_base, "should_see", "trust.should_see")
    for name in ("predict", "associate", "birth", "update", "commit"):
        _wrap(fusion.GlobalFusion, name, f"trust.{name}")
    _wrap(trust_conclave.ConclaveTrust, "_excluded", "trust.minimums")
    _wrap(trust_conclave.ConclaveTrust, "_score_round", "trust.score_round")
    from conclave_env.protocol import credentials, rsu, sensing, voting
    from conclave_env.protocol import round as round_mod

    _wrap(crypto.Verifier, "verify", "crypto.ed25519_verify")
    for mod in (credentials, round_mod, rsu, sensing, voting):  # ``sign`` imported by name
        if hasattr(mod, "sign"):
            _wrap(mod, "sign", "crypto.ed25519_sign")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--defense", default="conclave")
    parser.add_argument("--kernels", default="auto")
    parser.add_argument("--rounds", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=60)
    args = parser.parse_args()
    import conclave_env
    from conclave_env import kernels

    kernels_run = kernels.resolve(args.kernels)
    instrument()
    env = conclave_env.parallel_env(
        scene="bank", defense=args.defense, max_rounds=args.warmup + args.rounds + 1,
        kernels=kernels_run,
    )  # fmt: skip
    env.reset(seed=0)
    zeros = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    for _ in range(args.warmup):
        env.step(zeros)
    T.clear()
    N.clear()
    for _ in range(args.rounds):
        env.step(zeros)
    step = T["step"]
    stages = {
        k: {"ms": round(1000 * v / args.rounds, 4), "share": round(v / step, 4)}
        for k, v in sorted(T.items())
        if k != "step"
    }
    top = ("sense_round", "observations", "protocol", "trust")
    other = step - sum(T[k] for k in top)
    crypto_s = sum(v for k, v in T.items() if k.startswith("crypto."))
    out = {
        "defense": args.defense,
        "kernels": kernels_run,
        "rounds": args.rounds,
        "cpu_ms_per_round": round(1000 * step / args.rounds, 4),
        "stages": stages,
        "other_ms": round(1000 * other / args.rounds, 4),
        "crypto_ms_per_round": round(1000 * crypto_s / args.rounds, 4),
        "crypto_calls_per_round": {
            k: N[k] / args.rounds for k in sorted(N) if k.startswith("crypto.")
        },
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
