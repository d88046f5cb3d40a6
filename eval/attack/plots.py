"""The attack-discovery plots (PNG): per-player bars, damage against detection, action use."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from conclave_env.env.actions import ACTION_FIELDS, acting  # noqa: E402
from eval.plots import COLORS  # noqa: E402

BARS = (
    ("mean_damage", "mean damage per round", "damage_per_round.png"),
    ("damage_before_detection", "damage before first detection", "damage_before_detection.png"),
    ("caught_fraction", "fraction of rounds caught", "caught_fraction.png"),
    ("time_to_detection_s", "time to first detection (s)", "time_to_detection.png"),
)
KIND_MARKERS = {"honest": "o", "random": "x", "fault": "s", "scripted": "^", "learned": "*"}


def _save(fig, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    tmp.replace(path)


def plot_bars(summary: dict, key: str, label: str, path: Path) -> None:
    """One group of bars per player, one bar per defense (missing: not detected)."""
    defenses = list(summary["defenses"])
    names = list(next(iter(summary["defenses"].values())))
    fig, ax = plt.subplots(figsize=(max(8, 0.45 * len(names)), 4))
    width = 0.8 / max(len(defenses), 1)
    x = np.arange(len(names))
    for i, d in enumerate(defenses):
        vals = [summary["defenses"][d][n][key] for n in names]
        vals = [np.nan if v is None else v for v in vals]
        ax.bar(x + i * width, vals, width, label=d, color=COLORS.get(d))
    ax.set_xticks(x + width * (len(defenses) - 1) / 2, names, rotation=70, ha="right", fontsize=7)
    ax.set_ylabel(label)
    ax.grid(axis="y", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    _save(fig, path)


def plot_pareto(summary: dict, path: Path) -> None:
    """Per defense: each player a point (caught fraction, damage); the Pareto front drawn."""
    defenses = list(summary["defenses"])
    fig, axes = plt.subplots(1, len(defenses), figsize=(5 * len(defenses), 4), squeeze=False)
    for ax, d in zip(axes[0], defenses, strict=True):
        block = summary["defenses"][d]
        for n, b in block.items():
            ax.scatter(
                b["caught_fraction"],
                b["mean_damage"],
                marker=KIND_MARKERS.get(b["kind"], "o"),
                color="tab:red" if b["pareto"] else "tab:gray",
                s=60 if b["kind"] == "learned" else 25,
            )
            if b["pareto"] or b["kind"] == "learned":
                ax.annotate(n, (b["caught_fraction"], b["mean_damage"]), fontsize=7)
        front = sorted(
            (b["caught_fraction"], b["mean_damage"]) for b in block.values() if b["pareto"]
        )
        if front:
            ax.step(*zip(*front, strict=True), where="post", color="tab:red", lw=1)
        ax.set_title(d)
        ax.set_xlabel("fraction of rounds caught")
        ax.set_ylabel("mean damage per round")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)


def plot_actions(name: str, episodes: list, path: Path) -> None:
    """Histograms of each effective action component (active rounds) and the first trace."""
    acts = np.concatenate([np.array(e.actions) for e in episodes])
    on = acting(acts)  # where each component changes the report
    fig, axes = plt.subplots(2, 1, figsize=(10, 6))
    data = [acts[on[:, i], i] for i in range(len(ACTION_FIELDS))]
    axes[0].boxplot([d if len(d) else [0.0] for d in data], tick_labels=list(ACTION_FIELDS))
    axes[0].set_ylabel("effective value when active")
    share = [len(d) / max(len(acts), 1) for d in data]
    for i, s in enumerate(share):
        axes[0].annotate(f"{s:.0%}", (i + 1, 1.05), ha="center", fontsize=7)
    axes[0].set_ylim(-1.15, 1.2)
    trace = np.array(episodes[0].actions)
    trace_on = acting(trace)
    for i, f in enumerate(ACTION_FIELDS):
        if np.any(trace_on[:, i]):
            axes[1].plot(np.where(trace_on[:, i], trace[:, i], 0.0), label=f)
    axes[1].set_xlabel("round (first episode)")
    axes[1].set_ylabel("effective value")
    if axes[1].lines:
        axes[1].legend(fontsize=7, ncol=5)
    fig.suptitle(f"{name}: action components (active share above)")
    fig.tight_layout()
    _save(fig, path)


def plot_all(rows: list[dict], summary: dict, played: dict, out: Path) -> None:
    """Every plot of the report into ``out``."""
    for key, label, fname in BARS:
        plot_bars(summary, key, label, out / fname)
    plot_pareto(summary, out / "pareto.png")
    drawn = set()
    for name, episodes in played.items():
        if episodes:
            path = out / f"actions_{name}.png"
            plot_actions(name, episodes, path)
            drawn.add(path.name)
    # a report written into an older one's folder: the older players' action plots go, so
    # every plot in the folder is of this run
    for old in out.glob("actions_*.png"):
        if old.name not in drawn:
            old.unlink(missing_ok=True)
