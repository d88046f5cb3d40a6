"""``conclave simulate``: honest participants in the default scenario, what each one sensed."""

from __future__ import annotations

import argparse
from pathlib import Path

from conclave_env.argtypes import positive_int

HELP = "simulate the default scenario and print what each participant sensed"
DESCRIPTION = (
    "Run honest participants in the default scenario (4 CAVs, 2 CISs) and print, per "
    "participant, what it sensed, and the fused picture's error against ground truth."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The subcommand's options."""
    parser.add_argument(
        "--rounds", type=positive_int, default=60, help="rounds (1 s each), default 60"
    )
    parser.add_argument("--seed", type=int, default=0, help="episode seed, default 0")
    parser.add_argument(
        "--scene",
        choices=["bank", "live"],
        default="bank",
        help="recorded traffic (default) or live highway-env",
    )
    parser.add_argument(
        "--preset",
        choices=["full", "paper"],
        default="full",
        help="sensor constants: full-scale defaults or the paper rig's",
    )
    parser.add_argument(
        "--bank", type=Path, default=None, help="scene bank folder (default: the cached one)"
    )


def run(args: argparse.Namespace) -> int:
    """Simulate and print the summary."""
    from eval.simulate import format_summary, simulate

    summary = simulate(
        args.rounds,
        args.seed,
        args.scene,
        preset=args.preset,
        **({"bank": args.bank} if args.bank else {}),
    )
    print(format_summary(summary))
    return 0
