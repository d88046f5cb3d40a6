"""The ``conclave`` command line: the composition root of conclave-env."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from conclave_env.argtypes import positive_float, positive_int


def _list(text: str | None) -> list[str] | None:
    if text is None:
        return None
    return [x.strip() for x in text.split(",") if x.strip()]


def _severities(items: list[str]) -> dict[str, list[float]]:
    from conclave_env.errors import ConfigError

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
        "--rounds", type=positive_int, default=60, help="rounds (1 s each), default 60"
    )
    sim.add_argument("--seed", type=int, default=0, help="episode seed, default 0")
    sim.add_argument(
        "--scene",
        choices=["bank", "live"],
        default="bank",
        help="recorded traffic (default) or live highway-env",
    )
    sim.add_argument(
        "--preset",
        choices=["full", "paper"],
        default="full",
        help="sensor constants: full-scale defaults or the paper rig's",
    )
    sim.add_argument(
        "--bank", type=Path, default=None, help="scene bank folder (default: the cached one)"
    )

    ev = sub.add_parser(
        "eval",
        help="run an evaluation campaign: detection per fault class, CONClave vs TruPercept",
        description="Run faults x severity steps x runs x defenses, write results.csv, "
        "summary.json, report.md and plots into --out, and print the per-class detection table. "
        "The default (quick) protocol runs in a few minutes; --protocol paper is the paper's "
        "1,100 tests per defense.",
    )
    ev.add_argument(
        "--protocol",
        choices=["quick", "paper"],
        default="quick",
        help="quick (default): 3 severities, 2 runs; paper: the paper's protocol",
    )
    ev.add_argument("--faults", default=None, help="comma-separated fault ids (default: E1-E14)")
    ev.add_argument(
        "--defenses",
        default="conclave,trupercept,none",
        help="comma-separated defenses (default: conclave,trupercept,none)",
    )
    ev.add_argument("--runs", type=positive_int, default=None, help="runs per severity step")
    ev.add_argument(
        "--severities",
        action="append",
        default=[],
        metavar="FAULT=S1,S2,...",
        help="severity steps of one fault, e.g. E2=1,2,3 (repeatable)",
    )
    ev.add_argument("--seed", type=int, default=0, help="campaign seed, default 0")
    ev.add_argument(
        "--workers", type=positive_int, default=None, help="processes, default: all cores"
    )
    ev.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help="local process pool (default) or Ray tasks",
    )
    ev.add_argument("--address", default=None, help="Ray cluster address (with --backend ray)")
    ev.add_argument(
        "--out",
        type=Path,
        default=Path("results/campaign"),
        help="output folder, default results/campaign",
    )
    ev.add_argument("--resume", action="store_true", help="skip tests already in --out")
    ev.add_argument("--bank", type=Path, default=None, help="scene bank folder (default: cached)")
    ev.add_argument(
        "--attacker",
        default=None,
        metavar="scripted|MODEL.zip",
        help="'scripted': E5, E6, E13, E14 played by scripted attackers through "
        "actions; a model file: add a learned attacker's test to every run",
    )

    rp = sub.add_parser(
        "report",
        help="rebuild report.md, summary.json and plots from a campaign folder",
        description="Rebuild report.md, summary.json and the PNG plots from DIR/results.csv.",
    )
    rp.add_argument("folder", type=Path, help="campaign folder")

    from training import cli as train_cli

    train_cli.add_parser(sub)

    rec = sub.add_parser(
        "record",
        help="record a scene bank of highway-env traffic",
        description="Record K scenes of S seconds of highway-env intersection traffic into DIR.",
    )
    rec.add_argument("--scenes", type=positive_int, default=4, help="number of scenes, default 4")
    rec.add_argument(
        "--duration", type=positive_float, default=660.0, help="seconds per scene, default 660"
    )
    rec.add_argument("--out", type=Path, required=True, help="output folder")
    rec.add_argument("--seed", type=int, default=20240623, help="seed of scene 0, default 20240623")
    rec.add_argument(
        "--workers", type=positive_int, default=None, help="processes, default: all cores"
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
                args.rounds,
                args.seed,
                args.scene,
                preset=args.preset,
                **({"bank": args.bank} if args.bank else {}),
            )
            print(format_summary(summary))
        elif args.command == "eval":
            from eval.campaign import console_table, run_campaign
            from eval.spec import CampaignSpec

            spec = CampaignSpec.create(
                protocol=args.protocol,
                faults=_list(args.faults),
                defenses=_list(args.defenses),
                runs=args.runs,
                seed=args.seed,
                severities=_severities(args.severities),
                attacker=args.attacker,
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
        elif args.command == "report":
            from eval.report import build_report, console_table

            print(console_table(build_report(args.folder)))
            print(f"\nreport: {args.folder / 'report.md'}")
        elif args.command == "train":
            from training import cli as train_cli

            return train_cli.run(args)
        elif args.command == "record":
            from conclave_env.scene.bank import BankSpec, record_bank

            spec = BankSpec(scenes=args.scenes, duration_s=args.duration, base_seed=args.seed)
            folder = record_bank(spec, args.out, workers=args.workers)
            print(f"recorded {args.scenes} scenes of {args.duration:g} s into {folder}")
    except (ConclaveError, FileNotFoundError) as exc:
        print(f"conclave {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"conclave {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
