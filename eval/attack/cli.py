"""``conclave attack``'s options and run: parse, run attack discovery, print each front."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from conclave_env.errors import ConfigError
from eval.attack.runner import DEFAULT_ROUNDS, DEFENSES, run_attack

HELP = "attack discovery: which attackers damage the fused picture unseen, per defense"
DESCRIPTION = (
    "Play each defense (default conclave, trupercept, none) against honest, random, every "
    "fault E1-E14 and scripted attacker at --steps severities, and any --model, on the same "
    "seeds and scenes; write results.csv, summary.json, report.md and plots (damage per "
    "round, damage before first detection, caught fraction, time to first detection, the "
    "damage-against-detection Pareto front, what each action player does) into --out."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``conclave attack``'s options."""
    from conclave_env.argtypes import positive_int

    p.add_argument(
        "--defenses",
        default=",".join(DEFENSES),
        help="comma-separated defenses (registered names), default conclave,trupercept,none",
    )
    p.add_argument(
        "--target",
        default="cav_1",
        help="the attacking participant, default cav_1; comma-separated: faults, scripted and "
        "random players act on all of them together",
    )
    p.add_argument("--faults", default=None, help="comma-separated faults (default: all of E1-E14)")
    p.add_argument(
        "--steps",
        type=positive_int,
        default=1,
        help="severity steps per fault, spread over its range (default 1: the middle step)",
    )
    p.add_argument(
        "--seeds", default="0", help="comma-separated episode seeds, default 0 (same for all)"
    )
    p.add_argument(
        "--rounds", type=positive_int, default=DEFAULT_ROUNDS, help="attacked rounds per episode"
    )
    p.add_argument(
        "--warmup",
        type=int,
        default=0,
        help="honest rounds before the attack starts, default 0 (TruPercept scores nobody in "
        "its first 25 s; CONClave's online flag compares with the score 60 rounds before)",
    )
    p.add_argument(
        "--model",
        action="append",
        default=[],
        help="a trained model.zip, or a CEM model.json, to include (repeatable; its attackers "
        "from training.json)",
    )
    p.add_argument("--bank", type=Path, default=None, help="scene bank folder")
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="processes playing the episodes, default: all cores (the same results with any)",
    )
    p.add_argument("--out", type=Path, default=Path("results/attack"), help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run attack discovery from parsed arguments; print the summary table; exit code."""
    import sys

    from conclave_env.errors import ConclaveError

    def names(text):
        return [x.strip() for x in text.split(",") if x.strip()]

    try:
        seeds = []
        for s in names(args.seeds):
            if not s.isdigit():
                raise ConfigError("seeds", f"not a non-negative integer: {s!r}")
            seeds.append(int(s))
        summary = run_attack(
            args.out,
            defenses=names(args.defenses),
            target=args.target,
            faults=None if args.faults is None else names(args.faults),
            n_steps=args.steps,
            seeds=seeds,
            rounds=args.rounds,
            warmup=args.warmup,
            models=args.model,
            bank=args.bank,
            progress=not args.no_progress,
            workers=args.workers or os.cpu_count() or 1,
        )
    except ConclaveError as exc:
        print(f"conclave attack: error: {exc}", file=sys.stderr)
        return 2
    for defense, block in summary["defenses"].items():
        best = max(block, key=lambda n: block[n]["damage_before_detection"] or 0)
        print(
            f"{defense}: most damage before first detection: {best} "
            f"({block[best]['damage_before_detection']:.2f}); Pareto front: "
            + ", ".join(n for n in block if block[n]["pareto"])
        )
    print(f"report: {args.out / 'report.md'}")
    return 0


__all__ = ["DESCRIPTION", "HELP", "add_arguments", "run"]
