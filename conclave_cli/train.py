"""``conclave train``: train a learned attacker (the options and the run are training/cli.py's)."""

from __future__ import annotations

import argparse

from training.cli import DESCRIPTION, HELP

__all__ = ["DESCRIPTION", "HELP", "add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The subcommand's options (``--defense`` choices come from the defense registry)."""
    from training import cli

    cli.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Train, evaluate and print; returns the exit code."""
    from training import cli

    return cli.run(args)
