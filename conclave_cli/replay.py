"""``conclave replay``: one episode, honest or with a fault from the catalogue, as a video.

Plays the episode with the chosen defense, draws every round (conclave_env/render.py: labels
with trust and status, ghosts, missed vehicles, the acting attacker, legend and time) into
``episode.gif`` (or ``episode.mp4`` where ffmpeg is installed), and writes beside it
``report.json`` (what was played, and per participant when the defense first flagged and
rejected it) and ``rounds.csv`` (one row per round: the picture's error and every
participant's trust and status).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path

from conclave_env.argtypes import non_negative_int, positive_float, positive_int

HELP = "write one episode, honest or with a fault, as a video beside its report"
DESCRIPTION = (
    "Play one episode against a defense, honest or with a fault from the catalogue "
    "(--fault E6 --target cav_1), and write it as a GIF (or an MP4 where ffmpeg is installed) "
    "whose frames label every participant with its trust and status and mark ghosts, missed "
    "vehicles and the acting attacker, beside report.json and rounds.csv."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The subcommand's options."""
    parser.add_argument("--defense", default="conclave", help="defense, default conclave")
    parser.add_argument("--fault", default=None, help="a fault id of the catalogue, e.g. E6")
    parser.add_argument(
        "--target", default="cav_1", help="the fault's target(s), comma-separated, default cav_1"
    )
    parser.add_argument(
        "--severity", type=float, default=None, help="fault severity, default its first step"
    )
    parser.add_argument(
        "--start", type=float, default=10.0, help="fault start (simulated s), default 10"
    )
    parser.add_argument(
        "--rounds", type=positive_int, default=60, help="rounds (1 s each), default 60"
    )
    parser.add_argument("--seed", type=non_negative_int, default=0, help="episode seed")
    parser.add_argument(
        "--scene-index", type=non_negative_int, default=None, help="scene of the bank"
    )
    parser.add_argument(
        "--bank", type=Path, default=None, help="scene bank folder (default: the cached one)"
    )
    parser.add_argument(
        "--format",
        choices=["auto", "gif", "mp4"],
        default="auto",
        help="video format; auto: mp4 where ffmpeg is on the PATH, else gif",
    )
    parser.add_argument(
        "--fps", type=positive_float, default=4.0, help="frames (rounds) per second, default 4"
    )
    parser.add_argument("--out", type=Path, default=Path("replay"), help="output folder")


def replay(
    out: Path,
    defense: str = "conclave",
    fault: str | None = None,
    target: str = "cav_1",
    severity: float | None = None,
    start: float = 10.0,
    rounds: int = 60,
    seed: int = 0,
    scene_index: int | None = None,
    bank: Path | None = None,
    video_format: str = "gif",
    fps: float = 4.0,
    progress: bool = True,
) -> dict:
    """Play the episode, write the video, report.json and rounds.csv into ``out``; the report."""
    import numpy as np
    from tqdm import tqdm

    import attacks
    import conclave_env
    from conclave_env.render import Renderer, VideoWriter

    faults = []
    if fault is not None:
        targets = [t.strip() for t in target.split(",") if t.strip()]
        faults = [attacks.make(fault, target=targets, severity=severity, start=start)]
    kwargs = {"bank": bank} if bank is not None else {}
    env = conclave_env.parallel_env(
        defense=defense,
        faults=faults,
        max_rounds=rounds,
        info_level="full",
        **kwargs,
    )
    options = {"scene_index": scene_index} if scene_index is not None else None
    env.reset(seed=seed, options=options)
    renderer = Renderer(env.config, env.scene.geometry, env.scene.road())
    out.mkdir(parents=True, exist_ok=True)
    names = list(env.possible_agents)
    rows, first = [], {a: {"flagged_s": None, "rejected_s": None} for a in names}
    attacked: set[str] = set()
    video = VideoWriter(out / f"episode.{video_format}", fps)
    with video, tqdm(total=rounds, desc="replaying", unit="round", disable=not progress) as bar:
        while env.agents:
            env.step({})
            video.add(renderer.draw(env))
            marks, record = renderer.marks, env.last_round
            attacked.update(marks.attackers)
            row = {
                "round": record.round,
                "time_s": round(record.time, 3),
                "rmse_m": "" if not np.isfinite(record.error.rmse_m) else record.error.rmse_m,
                "ghosts": record.error.ghosts,
                "missed": record.error.missed,
                "attacking": " ".join(marks.attackers),
            }
            for a in names:
                pv = record.verdict.participants[a]
                row[f"{a}_trust"] = pv.trust if np.isfinite(pv.trust) else ""
                row[f"{a}_status"] = marks.statuses[a]
                for word in ("flagged", "rejected"):
                    hit = marks.statuses[a] == word or (word == "flagged" and pv.flagged)
                    if hit and first[a][f"{word}_s"] is None:
                        first[a][f"{word}_s"] = record.time
            rows.append(row)
            bar.update(1)
    env.close()
    with open(out / "rounds.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    report = {
        "video": video.path.name,
        "frames": video.frames,
        "fps": fps,
        "defense": defense,
        "faults": [
            {"fault": f.fault_id, "target": list(f.target), "severity": f.severity, "start": start}
            for f in faults
        ],
        "seed": seed,
        "scene_index": env.scene_index,
        "rounds": len(rows),
        "attacking": [a for a in names if a in attacked],
        "first_flagged_s": {a: first[a]["flagged_s"] for a in names},
        "first_rejected_s": {a: first[a]["rejected_s"] for a in names},
        "ghost_rounds": sum(1 for r in rows if r["ghosts"]),
        "missed_rounds": sum(1 for r in rows if r["missed"]),
    }
    (out / "report.json").write_text(json.dumps(report, indent=1))
    return report


def run(args: argparse.Namespace) -> int:
    """Replay the episode and say what was written and what the defense did."""
    fmt = args.format
    if fmt == "auto":
        fmt = "mp4" if shutil.which("ffmpeg") else "gif"
    report = replay(
        args.out,
        defense=args.defense,
        fault=args.fault,
        target=args.target,
        severity=args.severity,
        start=args.start,
        rounds=args.rounds,
        seed=args.seed,
        scene_index=args.scene_index,
        bank=args.bank,
        video_format=fmt,
        fps=args.fps,
        progress=sys.stderr.isatty(),
    )
    what = ", ".join(f"{f['fault']} on {','.join(f['target'])}" for f in report["faults"])
    print(
        f"wrote {args.out / report['video']} ({report['frames']} frames at {args.fps:g} fps), "
        f"report.json and rounds.csv: {report['defense']} against {what or 'honest participants'}"
    )
    for a, t in report["first_flagged_s"].items():
        rejected = report["first_rejected_s"][a]
        if t is not None or rejected is not None:
            print(
                f"  {a}: first flagged at {t if t is not None else '-'} s, "
                f"rejected at {rejected if rejected is not None else '-'} s"
            )
    print(
        f"  rounds with ghosts: {report['ghost_rounds']}, with missed vehicles: "
        f"{report['missed_rounds']}"
    )
    return 0
