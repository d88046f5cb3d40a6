"""The paper campaign's wall time, against raw highway-env timed before and after it, and its
results against the committed ones.

Runs ``conclave eval --protocol paper --defenses conclave,trupercept --workers 2`` (the
target: at most 4 minutes on the 2-core machine, the same detection results) as a user would, in
a child process, into a temporary folder. Prints one JSON object: the campaign's wall and CPU
seconds, the largest process's peak RSS (``ru_maxrss`` of the waited-for children: the largest
of them, the ``conclave eval`` parent or one of its workers), raw highway-env's steps/s before
and after (bench_env.py's ``raw_highway``) and the campaign's wall time in raw highway-env steps
(``wall_s * raw steps/s``: what the machine's speed of the moment cancels out of), and the
comparison of its ``results.csv`` with ``--compare`` (for the whole paper protocol, by default
``docs/results/paper/results.csv``), as ``--diff`` makes it.

    python benchmarks/bench_campaign.py [--protocol paper] [--workers 2] [--runs N] [--keep DIR]

``--keep DIR`` keeps the campaign's folder (results, summary, report, plots) in DIR;
``--kernels reference`` runs it with the numpy reference (``CONCLAVE_KERNELS``). ``--diff A B``
runs nothing: it compares two kept folders cell by cell, the verdict columns (detection, time
to detection, the mechanism that caught it, false alarms, targets) exactly and every float
within 1e-9 relative, and lists what differs by defense, fault and column.

"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_env import raw_highway  # noqa: E402

from eval.store import load_rows  # noqa: E402

IGNORED = {"wall_s"}  # the only column that differs between identical runs
#: columns compared exactly by ``diff``; every other column but ``IGNORED`` holds floats
VERDICTS = {
    "test_id", "defense", "fault", "fault_class", "severity", "run", "seed", "start_s",
    "targets", "detected", "ttd_s", "detected_by", "honest", "false_alarms",
}  # fmt: skip
RTOL = 1e-9


def diff(a: Path, b: Path) -> dict:
    """Cell by cell: verdict cells that differ, and float cells beyond ``RTOL`` relative (with
    the worst relative difference), per (defense, fault, column)."""

    def rows(path: Path) -> dict:
        folder = path.parent if path.suffix == ".csv" else path
        return {r["test_id"]: r for r in load_rows(folder)}

    ra, rb = rows(a), rows(b)
    common = sorted(ra.keys() & rb.keys())
    verdicts: dict[str, int] = {}
    floats: dict[str, dict] = {}
    for key in common:
        x, y = ra[key], rb[key]
        for col in x:
            if col in IGNORED or str(x[col]) == str(y.get(col)):
                continue
            where = f"{x['defense']}/{x['fault']}/{col}"
            if col in VERDICTS:
                verdicts[where] = verdicts.get(where, 0) + 1
                continue
            xs, ys = (
                [float(v) for v in str(x[col]).split()],
                [float(v) for v in str(y[col]).split()],
            )
            pairs = [(p, q) for p, q in zip(xs, ys, strict=False) if not (p != p and q != q)]
            rel = max((abs(p - q) / max(abs(p), abs(q), 1e-300) for p, q in pairs), default=0.0)
            if len(xs) != len(ys):
                rel = float("inf")
            if rel > RTOL:
                entry = floats.setdefault(where, {"cells": 0, "worst_rel": 0.0})
                entry["cells"] += 1
                entry["worst_rel"] = max(entry["worst_rel"], rel)
    return {
        "a": str(a),
        "b": str(b),
        "rows_compared": len(common),
        "rows_only_in_a": len(ra.keys() - rb.keys()),
        "rows_only_in_b": len(rb.keys() - ra.keys()),
        "verdict_cells_differing": sum(verdicts.values()),
        "verdicts": verdicts,
        "float_cells_beyond_rtol": sum(e["cells"] for e in floats.values()),
        "rtol": RTOL,
        "floats": {
            k: {"cells": v["cells"], "worst_rel": float(f"{v['worst_rel']:.3g}")}
            for k, v in sorted(floats.items())
        },
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--protocol", default="paper")
    p.add_argument("--defenses", default="conclave,trupercept")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--runs", type=int, default=None, help="runs per severity (default: protocol's)")
    p.add_argument("--faults", default=None, help="fault ids (default: all)")
    p.add_argument("--raw-steps", type=int, default=200)
    p.add_argument(
        "--compare", type=Path, default=None, help="results.csv to compare (paper: the committed)"
    )
    p.add_argument("--keep", type=Path, default=None, help="keep the campaign folder here")
    p.add_argument("--kernels", choices=("compiled", "reference"), default=None)
    p.add_argument("--diff", nargs=2, type=Path, metavar=("A", "B"), help="compare two folders")
    args = p.parse_args()
    if args.diff is not None:
        print(json.dumps(diff(*args.diff), indent=2))
        return
    if args.keep is not None and args.keep.exists():
        sys.exit(f"--keep: {args.keep} exists; choose a new folder")
    if args.compare is None and args.protocol == "paper" and not (args.runs or args.faults):
        args.compare = ROOT / "docs/results/paper/results.csv"
    raw_before = raw_highway(args.raw_steps)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "campaign"
        cmd = [sys.executable, "-c", "from conclave_cli import main; raise SystemExit(main())"]
        cmd += ["eval", "--protocol", args.protocol, "--defenses", args.defenses]
        cmd += ["--workers", str(args.workers), "--out", str(out)]
        if args.runs is not None:
            cmd += ["--runs", str(args.runs)]
        if args.faults is not None:
            cmd += ["--faults", args.faults]
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        env = dict(os.environ)
        if args.kernels is not None:
            env["CONCLAVE_KERNELS"] = args.kernels
        done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode != 0:
            sys.exit(f"conclave eval failed ({done.returncode}):\n{done.stderr[-2000:]}")
        result = None if args.compare is None else diff(out, args.compare)
        if args.keep is not None:
            shutil.copytree(out, args.keep)
    raw_after = raw_highway(args.raw_steps)
    raw_ms = (raw_before["ms_per_sim_s"] + raw_after["ms_per_sim_s"]) / 2
    print(
        json.dumps(
            {
                "command": " ".join(["conclave", *cmd[3:]]),
                "load_average_1min_start": round(load, 2),
                "wall_s": round(wall, 1),
                "cpu_s_children": round(usage.ru_utime + usage.ru_stime, 1),
                "peak_rss_mb_largest_process": round(usage.ru_maxrss / 1024, 1),
                "raw_highway_env": raw_before,
                "raw_highway_env_after": raw_after,
                "raw_steps_per_s_from_mean_ms": 1000 / raw_ms,
                "wall_in_raw_steps": round(wall * 1000 / raw_ms),
                "results": result,
                "targets": {"wall_s": "<= 240", "verdict_cells_differing": 0},
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
