"""``conclave eval``: an evaluation campaign, detection per fault class for each defense."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable
from pathlib import Path

from conclave_env.argtypes import positive_int
from conclave_env.errors import ConfigError

HELP = "run an evaluation campaign: detection per fault class, CONClave vs TruPercept"
DESCRIPTION = (
    "Run faults x severity steps x runs x defenses, write results.csv, summary.json, report.md "
    "and plots into --out, and print the per-class detection table. The default (quick) "
    "protocol runs in a few minutes; --protocol paper is the paper's 1,100 tests per defense."
)
DEFAULT_DEFENSES = "conclave,trupercept,none"


def names_of(known: Callable[[], Iterable[str]], what: str) -> Callable[[str], list[str]]:
    """An argparse type: a comma-separated list of registered names (``known()`` lists them)."""

    def parse(text: str) -> list[str]:
        items = [x.strip() for x in text.split(",") if x.strip()]
        names = list(known())
        unknown = [x for x in items if x not in names]
        if unknown:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {', '.join(unknown)} (known: {', '.join(names)})"
            )
        if not items:
            raise argparse.ArgumentTypeError(f"no {what} given")
        return items

    return parse


def severities(items: list[str]) -> dict[str, list[float]]:
    """``["E2=1,2,3", ...]`` -> ``{"E2": [1.0, 2.0, 3.0]}``; ConfigError for a malformed item."""
    out = {}
    for item in items:
        fault, sep, values = item.partition("=")
        if not sep or not values:
            raise ConfigError("severities", f"expected FAULT=S1,S2,..., got {item!r}")
        try:
            out[fault.strip()] = [float(v) for v in values.split(",")]
        except ValueError:
            raise ConfigError("severities", f"not numbers: {values!r}") from None
    return out


def fault_options(items: list[str]) -> dict[str, dict]:
    """``["E14:n=metres", "E5:per=detection"]`` -> ``{"E14": {"n": "metres"}, ...}`` (numbers
    read as numbers, ``true``/``false`` as booleans); ConfigError for a malformed item."""
    out: dict[str, dict] = {}
    for item in items:
        fault, sep, pair = item.partition(":")
        key, eq, value = pair.partition("=")
        if not sep or not eq or not fault.strip() or not key.strip() or not value.strip():
            raise ConfigError("fault_option", f"expected FAULT:NAME=VALUE, got {item!r}")
        value = value.strip()
        parsed: str | float | bool
        if value.lower() in ("true", "false"):
            parsed = value.lower() == "true"
        else:
            try:
                parsed = float(value)
            except ValueError:
                parsed = value
        out.setdefault(fault.strip(), {})[key.strip()] = parsed
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The subcommand's options; fault and defense names come from the registries."""
    from attacks import CATALOGUE
    from conclave_env.defense import DEFENSES

    parser.add_argument(
        "--protocol",
        choices=["quick", "paper"],
        default="quick",
        help="quick (default): 3 severities, 2 runs; paper: the paper's protocol",
    )
    parser.add_argument(
        "--faults",
        type=names_of(lambda: CATALOGUE, "fault"),
        default=None,
        help=f"comma-separated fault ids, from {', '.join(CATALOGUE)} (default: all)",
    )
    parser.add_argument(
        "--defenses",
        type=names_of(lambda: DEFENSES, "defense"),
        default=DEFAULT_DEFENSES,
        help=f"comma-separated defenses, from {', '.join(DEFENSES)} (default: {DEFAULT_DEFENSES})",
    )
    parser.add_argument("--runs", type=positive_int, default=None, help="runs per severity step")
    parser.add_argument(
        "--severities",
        action="append",
        default=[],
        metavar="FAULT=S1,S2,...",
        help="severity steps of one fault, e.g. E2=1,2,3 (repeatable)",
    )
    parser.add_argument(
        "--fault-option",
        action="append",
        default=[],
        metavar="FAULT:NAME=VALUE",
        help="an option of one fault, e.g. E5:per=detection or E14:n=metres (repeatable; "
        "docs/evaluation.md, fault table)",
    )
    parser.add_argument("--seed", type=int, default=0, help="campaign seed, default 0")
    parser.add_argument(
        "--workers", type=positive_int, default=None, help="processes, default: all cores"
    )
    parser.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help="local process pool (default) or Ray tasks",
    )
    parser.add_argument("--address", default=None, help="Ray cluster address (with --backend ray)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results/campaign"),
        help="output folder, default results/campaign",
    )
    parser.add_argument("--resume", action="store_true", help="skip tests already in --out")
    parser.add_argument(
        "--bank", type=Path, default=None, help="scene bank folder (default: cached)"
    )
    parser.add_argument(
        "--preset",
        choices=("full", "paper"),
        default="full",
        help="sensor and localization constants: full scale (default) or the paper rig's",
    )
    parser.add_argument(
        "--sensing",
        choices=("imperfect", "ideal"),
        default="imperfect",
        help="honest sensors: imperfect (default) or exactly their registered model",
    )
    parser.add_argument(
        "--attacker",
        default=None,
        metavar="scripted|MODEL",
        help="'scripted': E5, E6, E13, E14 played by scripted attackers through "
        "actions; a model file (an SB3 model.zip, or a CEM model.json): add a learned "
        "attacker's test to every run",
    )


def run(args: argparse.Namespace) -> int:
    """Run (or resume) the campaign and print the per-class table."""
    from eval.campaign import console_table, run_campaign
    from eval.spec import CampaignSpec

    spec = CampaignSpec.create(
        protocol=args.protocol,
        faults=args.faults,
        defenses=args.defenses,
        runs=args.runs,
        seed=args.seed,
        severities=severities(args.severities),
        attacker=args.attacker,
        scenario={"preset": args.preset, "sensing": args.sensing},
        fault_options=fault_options(args.fault_option),
    )
    summary = run_campaign(
        spec,
        args.out,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        resume=args.resume,
        bank=args.bank,
    )
    print(console_table(summary))
    print(f"\nreport: {args.out / 'report.md'}")
    return 0
