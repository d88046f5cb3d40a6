"""argparse types shared by the command line's subcommands: clear messages, no tracebacks."""

from __future__ import annotations

import argparse


def _bounded(kind, low: float, strict: bool, what: str):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None
        if value < low or (strict and value == low):
            bound = f"greater than {low:g}" if strict else f"at least {low:g}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {value}")
        return value

    return parse


positive_int = _bounded(int, 1, False, "an integer")
non_negative_int = _bounded(int, 0, False, "an integer")
positive_float = _bounded(float, 0.0, True, "a number")
