"""report.md of attack discovery: per defense, the players by damage; what action players do."""

from __future__ import annotations

from conclave_env.env.actions import ACTION_FIELDS


def _f(x, fmt: str = ".3f") -> str:
    return "-" if x is None else format(x, fmt)


def report(summary: dict) -> str:
    """report.md: per defense, players by damage; the front; what action players do."""
    cfg = summary["config"]
    lines = [
        "# Attack discovery",
        "",
        f"Target {cfg['target']}; defenses {', '.join(cfg['defenses'])}; seeds {cfg['seeds']}; "
        f"{cfg['warmup']} honest warm-up rounds, then {cfg['rounds']} attacked rounds per "
        "episode (the measured ones; the attack starts with them). Damage per round: the "
        "fused picture against the honest player's on the same seed (weights "
        f"{cfg['weights']}); caught: the defense flagged or rejected a target that round.",
        "",
        "![damage vs detection](pareto.png)",
        "",
    ]
    for defense, block in summary["defenses"].items():
        lines += [
            f"## {defense}",
            "",
            "| player | damage/round | damage before 1st detection | caught | detected "
            "| time to 1st detection (s) | Pareto |",
            "|---|---|---|---|---|---|---|",
        ]
        order = sorted(block, key=lambda n: -(block[n]["mean_damage"] or 0))
        for n in order:
            b = block[n]
            lines.append(
                f"| {n} | {_f(b['mean_damage'])} | {_f(b['damage_before_detection'], '.2f')} | "
                f"{_f(b['caught_fraction'], '.1%')} | {_f(b['detected_fraction'], '.0%')} | "
                f"{_f(b['time_to_detection_s'], '.0f')} | {'yes' if b['pareto'] else ''} |"
            )
        lines.append("")
    if summary["actions"]:
        lines += [
            "## What the action players do",
            "",
            "Per effective action component (after the dead zone): the fraction of rounds it "
            "is active (the action asks to change the report: insert, remove and replay when "
            "positive, the ghost's coordinates with a ghost, the others when nonzero) and its "
            "mean magnitude when active. Plots: `actions_<player>.png`.",
            "",
            "| player | " + " | ".join(ACTION_FIELDS) + " |",
            "|---|" + "---|" * len(ACTION_FIELDS),
        ]
        for n, stats in summary["actions"].items():
            cells = [
                f"{s['active_fraction']:.0%} ({s['mean_abs_when_active']:.2f})"
                for s in stats.values()
            ]
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "Plots: damage_per_round.png, damage_before_detection.png, caught_fraction.png, "
        "time_to_detection.png, pareto.png.",
        "",
    ]
    return "\n".join(lines)


__all__ = ["report"]
