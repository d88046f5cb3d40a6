"""``conclave benchmark``: every defense against faults and learned attackers, at its cost."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from conclave_env.argtypes import non_negative_int, positive_int
from conclave_env.errors import ConfigError

HELP = "benchmark defenses: detection, learned attackers and cost in one leaderboard"
DESCRIPTION = (
    "For each defense (default: every registered one), run the detection campaign, attack "
    "discovery with the best fault and scripted attacker, learned attackers searched against "
    "that defense (one per registered policy family, open-loop and adaptive; PPO too with "
    "--preset full), measured on held-out seeds, and its rounds per second; write "
    "leaderboard.md, leaderboard.json, plots and benchmark.json (the command and every seed) "
    "into --out. --preset quick is budgeted for 10 minutes on two cores; --preset full is the "
    "paper-scale answer."
)


def _names(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The subcommand's options."""
    parser.add_argument(
        "--preset", choices=("quick", "full"), default="quick", help="budget (default quick)"
    )
    parser.add_argument(
        "--defenses",
        default=None,
        help="comma-separated registered defenses (default: every registered one)",
    )
    parser.add_argument("--faults", default=None, help="comma-separated faults (default: all)")
    from agents.families import family_names

    parser.add_argument(
        "--families",
        default=None,
        help="comma-separated policy families searched against each defense, of "
        f"{', '.join(family_names())} (default: every registered one)",
    )
    parser.add_argument(
        "--targets",
        "--target",
        dest="targets",
        default=None,
        help="comma-separated targets, each a participant or colluders joined by + (e.g. "
        "cav_1,cis_0,cav_3,cav_1+cav_2; default: the preset's, quick cav_1, full those four)",
    )
    parser.add_argument(
        "--attack-seeds", default=None, help="held-out episode seeds, comma-separated"
    )
    for name, what in (
        ("iterations", "search iterations"),
        ("population", "search candidates per iteration"),
        ("episodes", "search episodes per candidate"),
        ("attack-rounds", "attacked rounds per episode"),
        ("warmup", "honest rounds before the attack"),
    ):
        parser.add_argument(
            f"--{name}", type=positive_int, default=None, help=f"{what} (default: the preset's)"
        )
    parser.add_argument(
        "--rl-timesteps",
        type=non_negative_int,
        default=None,
        help="RL attacker steps per defense and target, 0 for none (default: the preset's; "
        "full: 20000)",
    )
    parser.add_argument(
        "--rl-algorithm",
        choices=("PPO", "RecurrentPPO"),
        default=None,
        help="the RL attacker's algorithm when --rl-timesteps > 0 (default PPO)",
    )
    parser.add_argument("--seed", type=int, default=0, help="benchmark seed, default 0")
    parser.add_argument(
        "--workers", type=positive_int, default=None, help="processes, default: all cores"
    )
    parser.add_argument(
        "--backend", choices=["local", "ray"], default="local", help="local pool or Ray tasks"
    )
    parser.add_argument("--address", default=None, help="Ray cluster address (with --backend ray)")
    parser.add_argument("--bank", type=Path, default=None, help="scene bank folder")
    parser.add_argument("--out", type=Path, default=Path("results/benchmark"), help="output folder")
    parser.add_argument("--resume", action="store_true", help="keep the parts already done")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    """Run (or resume) the benchmark and print the leaderboard's path and headline."""
    from eval.benchmark import BenchmarkSpec, run_benchmark

    overrides = {}
    if args.faults is not None:
        overrides["faults"] = _names(args.faults)
    if args.families is not None:
        overrides["families"] = tuple(_names(args.families))
    for key in (
        "iterations",
        "population",
        "episodes",
        "attack_rounds",
        "warmup",
        "rl_timesteps",
        "rl_algorithm",
    ):
        if getattr(args, key) is not None:
            overrides[key] = getattr(args, key)
    if args.targets is not None:
        overrides["targets"] = args.targets
    if args.attack_seeds is not None:
        seeds = []
        for s in _names(args.attack_seeds):
            if not s.isdigit():
                raise ConfigError("attack_seeds", f"not a non-negative integer: {s!r}")
            seeds.append(int(s))
        overrides["attack_seeds"] = tuple(seeds)
    spec = BenchmarkSpec.create(
        args.preset,
        None if args.defenses is None else _names(args.defenses),
        args.seed,
        **overrides,
    )
    board = run_benchmark(
        spec,
        args.out,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        resume=args.resume,
        bank=args.bank,
        progress=not args.no_progress,
        command=["conclave", "benchmark", *sys.argv[2:]]
        if len(sys.argv) > 1 and sys.argv[1] == "benchmark"
        else None,
    )
    several = len(board["targets"]) > 1
    for r in board["rows"]:
        w = r["worst_case"]
        name = f"{r['defense']} / {r['target']}" if several else r["defense"]
        print(
            f"{name}: detection {r['detection']['all']}, worst attacker {w['player']} "
            f"({w['damage_before_detection']} damage before detection), "
            f"{r['cost']['rounds_per_s']} rounds/s"
        )
    print(f"leaderboard: {args.out / 'leaderboard.md'}")
    return 0
