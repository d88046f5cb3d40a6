"""The benchmark's leaderboard and plots, read from the parts' own files in its folder.

``leaderboard.json``: one row per defense and target with the campaign's detection (the
defense's: per class, all, MTTD, false alarms fault-free and under a fault, the same in each of
its rows), each attacker's measures of that target on the held-out seeds
(the best fault and the best scripted attacker by damage before detection, every learned
attacker), the worst of them, what the adaptive family gains over the open-loop one, and the
cost (the defense's). ``leaderboard.md`` shows the same as tables (detection and cost per
defense, the attackers per defense and target, a target column only when there are several;
a board naming one ``target`` instead of a ``targets`` list renders without a target
column);
``detection.png``, ``pareto.png`` and ``adaptivity.png`` plot them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from conclave_env.io import atomic_write_text
from eval.benchmark import part_dir

CLASSES = ("sensor_extrinsics", "injection_removal", "software", "communication")
MEASURES = ("damage_before_detection", "mean_damage", "caught_fraction", "time_to_detection_s")
LEADERBOARD_JSON = "leaderboard.json"
LEADERBOARD_MD = "leaderboard.md"
#: line styles of the Pareto fronts, one per target (colours: one per defense)
FRONT_STYLES = ("-o", "--s", ":^", "-.D", "-v")


def _r(x: Any, nd: int = 4) -> Any:
    """``x`` rounded to ``nd`` digits; None for a missing or NaN value."""
    return None if x is None or x != x else round(float(x), nd)


def _attacker(name: str, block: dict) -> dict[str, Any]:
    return {"player": name, **{m: _r(block[m]) for m in MEASURES}}


def _best(block: dict, kind: str) -> dict[str, Any] | None:
    names = [n for n in block if block[n]["kind"] == kind]
    if not names:
        return None
    best = max(names, key=lambda n: block[n]["damage_before_detection"] or 0.0)
    return _attacker(best, block[best])


def _learned_names(spec) -> list[str]:
    """The learned attackers' labels, in the order attack discovery was given their models."""
    rl = getattr(spec, "rl_algorithm", "PPO").lower()
    return list(spec.families) + ([rl] if spec.rl_timesteps else [])


def _attack_block(out: Path, defense: str, target: str) -> dict:
    """Attack discovery's summary of ``defense`` for ``target``, per player."""
    path = part_dir(out, "attack", defense, target) / "summary.json"
    return json.loads(path.read_text())["defenses"][defense]


def leaderboard(out: Path, spec) -> dict[str, Any]:
    """The leaderboard's content from ``out``'s campaign, attack, search and cost files."""
    campaign = json.loads((out / "campaign" / "summary.json").read_text())["defenses"]
    cost = json.loads((out / "cost.json").read_text())
    raw = (cost.get("raw_highway") or {}).get("steps_per_s")
    rows = []
    for d, t in ((d, t) for d in spec.defenses for t in spec.targets):
        det = campaign.get(d, {})
        classes = det.get("classes", {})
        every = det.get("all", {})
        block = _attack_block(out, d, t)
        learned = {}
        for i, label in enumerate(_learned_names(spec)):
            names = [n for n in block if n.startswith(f"learned-{i}-") and "sampled" not in n]
            if names:
                learned[label] = _attacker(names[0], block[names[0]])
        search = {}
        for f in spec.families:
            record = json.loads((part_dir(out, "search", d, t) / f / "training.json").read_text())
            last = record["iterations"][-1]
            search[f] = {
                "iterations": len(record["iterations"]),
                "rounds": record["timesteps_done"],
                "final_mean_score": _r(last["mean_policy_score"]),
                "best": record["best"],
            }
        measured = [(n, b) for n, b in block.items() if b["kind"] != "honest"]
        worst = max(measured, key=lambda nb: nb[1]["damage_before_detection"] or 0.0)
        gain = None
        if "linear" in learned and "adaptive" in learned:
            gain = _r(
                learned["adaptive"]["damage_before_detection"]
                - learned["linear"]["damage_before_detection"]
            )
        c = cost["defenses"][d]
        rows.append(
            {
                "defense": d,
                "target": t,
                "detection": {
                    "classes": {k: _r(classes.get(k, {}).get("detection_rate")) for k in CLASSES},
                    "all": _r(every.get("detection_rate")),
                    "mttd_s": _r(every.get("mttd_s"), 2),
                    "false_alarm_rate_fault_free": _r(det.get("false_alarm_rate_fault_free")),
                    "false_alarm_rate_under_fault": _r(det.get("false_alarm_rate_under_fault")),
                    "tests": every.get("tests", 0),
                },
                "attackers": {
                    "best_fault": _best(block, "fault"),
                    "best_scripted": _best(block, "scripted"),
                    **learned,
                },
                "worst_case": _attacker(*worst),
                "adaptive_gain_damage_before_detection": gain,
                "search": search,
                "cost": {
                    "rounds_per_s": _r(c["rounds_per_s"], 1),
                    "rounds_per_cpu_s": _r(c["rounds_per_cpu_s"], 1),
                    "x_raw_highway": _r(c["rounds_per_s"] / raw, 3) if raw else None,
                },
            }
        )
    return {
        "preset": spec.preset,
        "targets": list(spec.targets),
        "held_out_seeds": list(spec.attack_seeds),
        "attack_rounds": spec.attack_rounds,
        "warmup_rounds": spec.warmup,
        "search_budget": {
            "iterations": spec.iterations,
            "population": spec.population,
            "episodes": spec.episodes,
            "rl_timesteps": spec.rl_timesteps,
            "rl_algorithm": getattr(spec, "rl_algorithm", "PPO"),
        },
        "raw_highway_steps_per_s": _r(raw, 1),
        "rows": rows,
    }


def _f(x: Any, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _cell(a: dict | None) -> str:
    if a is None:
        return "-"
    return (
        f"{_f(a['damage_before_detection'], '.2f')} / {_f(a['mean_damage'], '.3f')} / "
        f"{_f(a['caught_fraction'], '.0%')} / {_f(a['time_to_detection_s'], '.0f')}"
    )


def _targets(board: dict) -> list[str]:
    """The board's targets (its ``targets`` list, or the one ``target`` it names)."""
    return list(board["targets"]) if "targets" in board else [board["target"]]


def _per_defense(rows: list[dict]) -> list[dict]:
    """The first row of each defense, in order (detection and cost are the defense's)."""
    return list({r["defense"]: r for r in reversed(rows)}.values())[::-1]


def _label(row: dict, several: bool) -> str:
    return f"{row['defense']} / {row['target']}" if several else row["defense"]


def markdown(board: dict) -> str:
    """leaderboard.md: detection and cost per defense, the attackers per defense and target."""
    b = board["search_budget"]
    targets = _targets(board)
    several = len(targets) > 1
    folders = "attack/<defense>/<target>/" if "targets" in board else "attack/<defense>/"
    lines = [
        "# Benchmark: defenses against faults and learned attackers",
        "",
        f"Preset {board['preset']}. Detection: the campaign (campaign/report.md). Attackers: "
        f"target{'s' if several else ''} {', '.join(targets)}, held-out seeds "
        f"{board['held_out_seeds']}, "
        f"{board['warmup_rounds']} honest rounds then {board['attack_rounds']} attacked rounds "
        f"({folders}report.md). Learned attackers trained against each defense: the "
        f"cross-entropy search, {b['iterations']} iterations x {b['population']} candidates x "
        f"{b['episodes']} episode(s) per family"
        + (
            f", {b.get('rl_algorithm', 'PPO')} {b['rl_timesteps']} steps"
            if b["rl_timesteps"]
            else ""
        )
        + ".",
        "",
        "## Detection (campaign)",
        "",
        "| defense | all | extrinsics | injection/removal | software | communication | MTTD (s) "
        "| false alarms fault-free | false alarms under fault |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in _per_defense(board["rows"]):
        d = r["detection"]
        cls = " | ".join(_f(d["classes"][k], ".0%") for k in CLASSES)
        lines.append(
            f"| {r['defense']} | {_f(d['all'], '.0%')} | {cls} | {_f(d['mttd_s'], '.1f')} | "
            f"{_f(d['false_alarm_rate_fault_free'], '.1%')} | "
            f"{_f(d['false_alarm_rate_under_fault'], '.1%')} |"
        )
    labels = list(dict.fromkeys(k for r in board["rows"] for k in r["attackers"]))
    first = "| defense | target | " if several else "| defense | "
    lines += [
        "",
        "## Attackers (held-out seeds)",
        "",
        "Each cell: damage before first detection / mean damage per round / caught fraction / "
        "time to first detection (s). Best fault and best scripted: the most damage before "
        "detection among every fault E1-E14 and every scripted attacker.",
        "",
        first + " | ".join(labels) + " | worst case | adaptive gain |",
        "|---|" + "---|" * (len(labels) + 2 + several),
    ]
    for r in board["rows"]:
        cells = [_cell(r["attackers"].get(k)) for k in labels]
        worst = r["worst_case"]
        lines.append(
            f"| {r['defense']} | "
            + (f"{r['target']} | " if several else "")
            + " | ".join(cells)
            + f" | {worst['player']} ({_f(worst['damage_before_detection'], '.2f')}) | "
            f"{_f(r['adaptive_gain_damage_before_detection'], '+.2f')} |"
        )
    names = {
        k: ", ".join(f"{_label(r, several)}: {r['attackers'][k]['player']}" for r in board["rows"])
        for k in ("best_fault", "best_scripted")
        if all(r["attackers"].get(k) for r in board["rows"])
    }
    lines += [""] + [f"- {k}: {v}" for k, v in names.items()]
    lines += [
        "",
        "## Cost",
        "",
        f"Rounds per second of an honest episode, timed one defense after the other in the "
        f"same run; raw highway-env: {_f(board['raw_highway_steps_per_s'], '.1f')} steps/s.",
        "",
        "| defense | rounds/s | rounds per CPU s | x raw highway-env |",
        "|---|---|---|---|",
    ]
    for r in _per_defense(board["rows"]):
        c = r["cost"]
        lines.append(
            f"| {r['defense']} | {_f(c['rounds_per_s'], '.1f')} | "
            f"{_f(c['rounds_per_cpu_s'], '.1f')} | {_f(c['x_raw_highway'], '.2f')} |"
        )
    lines += [
        "",
        "![detection](detection.png) ![pareto](pareto.png) ![adaptivity](adaptivity.png)",
        "",
        "Commands and seeds: benchmark.json.",
        "",
    ]
    return "\n".join(lines)


def plot(out: Path, board: dict) -> None:
    """detection.png, pareto.png (every defense's points and front), adaptivity.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from eval.attack import pareto_front

    rows = board["rows"]
    several = len(_targets(board)) > 1
    defenses = _per_defense(rows)
    n = len(defenses)
    width = 0.8 / max(1, n)
    fig, ax = plt.subplots(figsize=(9, 4))
    x = np.arange(len(CLASSES) + 1)
    for i, r in enumerate(defenses):
        det = r["detection"]
        vals = [det["classes"][k] or 0.0 for k in CLASSES] + [det["all"] or 0.0]
        ax.bar(x + (i - (n - 1) / 2) * width, vals, width, label=r["defense"])
    ax.set_xticks(x, [*(k.replace("_", "\n") for k in CLASSES), "all"])
    ax.set_ylabel("detection rate")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("Per-class detection (campaign)")
    fig.tight_layout()
    fig.savefig(out / "detection.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    styles = {t: FRONT_STYLES[i % len(FRONT_STYLES)] for i, t in enumerate(_targets(board))}
    order = [r["defense"] for r in defenses]
    for r in rows:
        block = _attack_block(out, r["defense"], r["target"])
        pts = [(b["caught_fraction"], b["mean_damage"]) for b in block.values()]
        color = colors[order.index(r["defense"]) % len(colors)]
        ax.scatter(*zip(*pts, strict=True), s=12, color=color, alpha=0.5)
        front = sorted(pts[j] for j in pareto_front(pts))
        style = styles.get(r["target"], "-o")
        ax.plot(*zip(*front, strict=True), style, ms=4, color=color, label=_label(r, several))
    ax.set_xlabel("caught fraction")
    ax.set_ylabel("mean damage per round")
    ax.set_title("Damage against detection: each defense's Pareto front")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "pareto.png", dpi=110)
    plt.close(fig)

    labels = list(dict.fromkeys(k for r in rows for k in r["attackers"]))
    fig, ax = plt.subplots(figsize=(9, 4))
    x = np.arange(len(rows))
    w = 0.8 / max(1, len(labels))
    for j, k in enumerate(labels):
        vals = [(r["attackers"].get(k) or {}).get("damage_before_detection") or 0.0 for r in rows]
        ax.bar(x + (j - (len(labels) - 1) / 2) * w, vals, w, label=k)
    ax.set_xticks(x, [_label(r, several) for r in rows], rotation=20, fontsize=8)
    ax.set_ylabel("damage before first detection")
    ax.set_title("Attackers per defense (held-out seeds)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "adaptivity.png", dpi=110)
    plt.close(fig)


def write_leaderboard(out: Path, spec) -> dict[str, Any]:
    """Write leaderboard.json, leaderboard.md and the plots into ``out``; the leaderboard."""
    board = leaderboard(Path(out), spec)
    atomic_write_text(out / LEADERBOARD_JSON, json.dumps(board, indent=1, allow_nan=False) + "\n")
    atomic_write_text(out / LEADERBOARD_MD, markdown(board))
    plot(Path(out), board)
    return board


__all__ = ["leaderboard", "markdown", "plot", "write_leaderboard"]
