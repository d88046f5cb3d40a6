"""Memory of one worker: the peak resident set of a fresh process that plays ``--rounds`` bank
rounds of each of three defenses (conclave, trupercept, none), once per kernels choice.

Prints one JSON object: per kernels choice, the peak RSS in MB and whether highway-env was
imported (a process replaying the bank never needs it). The target: at most 300 MB.

    python benchmarks/bench_memory.py [--rounds 60] [--kernels reference,compiled]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = """
import json, resource, sys
import numpy as np
import conclave_env
for defense in ("conclave", "trupercept", "none"):
    env = conclave_env.parallel_env(defense=defense, max_rounds={rounds})
    env.reset(seed=3)
    zeros = {{a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}}
    for _ in range({rounds}):
        env.step(zeros)
    env.close()
print(json.dumps({{
    "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    "highway_env_imported": "highway_env" in sys.modules,
    "numba_imported": "numba" in sys.modules,
}}))
"""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=60)
    p.add_argument("--kernels", default="reference,compiled")
    args = p.parse_args()
    out = {"rounds_per_defense": args.rounds, "target": {"peak_rss_mb": "<= 300"}}
    for kernels in args.kernels.split(","):
        env = {**os.environ, "CONCLAVE_KERNELS": kernels, "PYTHONPATH": str(ROOT)}
        done = subprocess.run(
            [sys.executable, "-c", _CHILD.format(rounds=args.rounds)],
            capture_output=True,
            text=True,
            env=env,
            cwd=ROOT,
        )
        if done.returncode != 0:
            sys.exit(f"the {kernels} worker failed:\n{done.stderr[-2000:]}")
        out[kernels] = json.loads(done.stdout.strip().splitlines()[-1])
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
