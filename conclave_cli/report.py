"""``conclave report DIR``: rebuild a campaign folder's report, summary and plots."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "rebuild report.md, summary.json and plots from a campaign folder"
DESCRIPTION = "Rebuild report.md, summary.json and the PNG plots from DIR/results.csv."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The subcommand's options."""
    parser.add_argument("folder", type=Path, help="campaign folder")


def run(args: argparse.Namespace) -> int:
    """Rebuild and print the per-class table."""
    from eval.report import build_report, console_table

    print(console_table(build_report(args.folder)))
    print(f"\nreport: {args.folder / 'report.md'}")
    return 0
