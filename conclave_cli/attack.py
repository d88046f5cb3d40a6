"""``conclave attack``: attack discovery (the options and the run are eval/attack/cli.py's)."""

from __future__ import annotations

import argparse

from eval.attack.cli import DESCRIPTION, HELP

__all__ = ["DESCRIPTION", "HELP", "add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The subcommand's options."""
    from eval.attack import cli

    cli.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Play every defense against every attacker, write the folder, print the fronts."""
    from eval.attack import cli

    return cli.run(args)
