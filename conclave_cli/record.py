"""``conclave record``: record a scene bank of highway-env intersection traffic."""

from __future__ import annotations

import argparse
from pathlib import Path

from conclave_env.argtypes import positive_float, positive_int

HELP = "record a scene bank of highway-env traffic"
DESCRIPTION = "Record K scenes of S seconds of highway-env intersection traffic into DIR."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The subcommand's options."""
    parser.add_argument(
        "--scenes", type=positive_int, default=4, help="number of scenes, default 4"
    )
    parser.add_argument(
        "--duration", type=positive_float, default=660.0, help="seconds per scene, default 660"
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument(
        "--seed", type=int, default=20240623, help="seed of scene 0, default 20240623"
    )
    parser.add_argument(
        "--workers", type=positive_int, default=None, help="processes, default: all cores"
    )


def run(args: argparse.Namespace) -> int:
    """Record the bank and say where it is."""
    from conclave_env.scene.bank import BankSpec, record_bank

    spec = BankSpec(scenes=args.scenes, duration_s=args.duration, base_seed=args.seed)
    folder = record_bank(spec, args.out, workers=args.workers)
    print(f"recorded {args.scenes} scenes of {args.duration:g} s into {folder}")
    return 0
