"""The ``conclave`` command line: one module per subcommand, each with the same small interface.

Every subcommand module of this package (listed in ``COMMANDS``) defines ``HELP`` (one line for
``conclave --help``), ``DESCRIPTION`` (its own ``--help``), ``add_arguments(parser)`` and
``run(args) -> int`` (the exit code). ``main`` turns every ConclaveError (bad input, named
field) and a missing file into one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from types import ModuleType

#: subcommand modules, in the order ``conclave --help`` lists them
COMMANDS = ("eval", "report", "train", "attack", "benchmark", "replay", "simulate", "record")


def command(name: str) -> ModuleType:
    """The module of subcommand ``name``."""
    return importlib.import_module(f"{__name__}.{name}")


def build_parser() -> argparse.ArgumentParser:
    """The full parser: every subcommand of ``COMMANDS`` with its arguments."""
    parser = argparse.ArgumentParser(
        prog="conclave",
        description="conclave-env: secure cooperative perception (CONClave, DAC 2024) as a "
        "PettingZoo/Gymnasium environment.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        module = command(name)
        p = sub.add_parser(name, help=module.HELP, description=module.DESCRIPTION)
        module.add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code. Errors are one line on stderr, never a traceback."""
    from conclave_env.errors import ConclaveError

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(command(args.command).run(args) or 0)
    except (ConclaveError, FileNotFoundError) as exc:
        print(f"conclave {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"conclave {args.command}: interrupted", file=sys.stderr)
        return 130


__all__ = ["COMMANDS", "build_parser", "command", "main"]
