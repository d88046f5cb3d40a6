"""``conclave attack``: attack discovery (the options and the run are eval/attack.py's)."""

from __future__ import annotations

import argparse

from eval.attack import DESCRIPTION, HELP

__all__ = ["DESCRIPTION", "HELP", "add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The subcommand's options."""
    from eval import attack

    attack.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Play every defense against every attacker, write the folder, print the fronts."""
    from eval import attack

    return attack.run(args)
