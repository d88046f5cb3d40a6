"""The ``conclave`` command line: the composition root of conclave-env."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="conclave",
        description="conclave-env: secure cooperative perception (CONClave, DAC 2024) as a "
        "PettingZoo/Gymnasium environment.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    sim = sub.add_parser(
        "simulate",
        help="simulate the default scenario and print what each participant sensed",
        description="Run honest participants in the default scenario (4 CAVs, 2 CISs) and print, "
        "per participant, what it sensed, and the fused picture's error against ground truth.",
    )
    sim.add_argument(
        "--rounds", type=_positive_int, default=60, help="rounds (1 s each), default 60"
    )
    sim.add_argument("--seed", type=int, default=0, help="episode seed, default 0")
    sim.add_argument("--scene", choices=["bank", "live"], default="bank",
                     help="recorded traffic (default) or live highway-env")  # fmt: skip
    sim.add_argument("--preset", choices=["full", "paper"], default="full",
                     help="sensor constants: full-scale defaults or the paper rig's")  # fmt: skip
    sim.add_argument("--bank", type=Path, default=None,
                     help="scene bank folder (default: the cached one)")  # fmt: skip

    rec = sub.add_parser(
        "record",
        help="record a scene bank of highway-env traffic",
        description="Record K scenes of S seconds of highway-env intersection traffic into DIR.",
    )
    rec.add_argument("--scenes", type=_positive_int, default=4, help="number of scenes, default 4")
    rec.add_argument(
        "--duration", type=_positive_float, default=660.0, help="seconds per scene, default 660"
    )
    rec.add_argument("--out", type=Path, required=True, help="output folder")
    rec.add_argument("--seed", type=int, default=20240623, help="seed of scene 0, default 20240623")
    rec.add_argument(
        "--workers", type=_positive_int, default=None, help="processes, default: all cores"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code. Errors are one line on stderr, never a traceback."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    from conclave_env.errors import ConclaveError

    try:
        if args.command == "simulate":
            from eval.simulate import format_summary, simulate

            summary = simulate(
                args.rounds, args.seed, args.scene, preset=args.preset,
                **({"bank": args.bank} if args.bank else {}),
            )  # fmt: skip
            print(format_summary(summary))
        elif args.command == "record":
            from conclave_env.scene.bank import BankSpec, record_bank

            spec = BankSpec(scenes=args.scenes, duration_s=args.duration, base_seed=args.seed)
            folder = record_bank(spec, args.out, workers=args.workers)
            print(f"recorded {args.scenes} scenes of {args.duration:g} s into {folder}")
    except ConclaveError as exc:
        print(f"conclave {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"conclave {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
