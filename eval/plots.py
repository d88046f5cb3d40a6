"""The campaign's plots (PNG): time to detection, detection vs severity, traces, the sweep."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from conclave_env.defense import ScoreDirection, score_direction_of  # noqa: E402
from eval.detection import PAPER_FALL, PAPER_RATIO  # noqa: E402
from eval.summary import threshold_sweep  # noqa: E402

COLORS = {"conclave": "tab:blue", "trupercept": "tab:orange", "none": "tab:gray"}


def _num(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def _order(fault_id: str) -> int:
    return int(fault_id[1:]) if fault_id[1:].isdigit() else 99


def _faults(rows):
    """The campaign's faults, E1 first."""
    return sorted({r["fault"] for r in rows if r["fault"] != "none"}, key=_order)


def _per_fault_grid(rows, defenses, statistic, ylabel, ylim, title, path: Path) -> None:
    """One panel per fault: ``statistic(rows at one severity)`` against severity, per defense."""
    faults = _faults(rows)
    cols = 4
    nrows = int(np.ceil(len(faults) / cols)) or 1
    fig, axes = plt.subplots(nrows, cols, figsize=(4 * cols, 2.8 * nrows), squeeze=False)
    for ax, fault in zip(axes.flat, faults, strict=False):
        for d in defenses:
            sel = [r for r in rows if r["defense"] == d and r["fault"] == fault]
            sev = sorted({_num(r["severity"]) for r in sel})
            values = [statistic([r for r in sel if _num(r["severity"]) == s]) for s in sev]
            ax.plot(sev, values, "o-", color=COLORS.get(d), label=d)
        ax.set_title(fault)
        ax.set_xlabel("severity")
        ax.set_ylabel(ylabel)
        ax.set_ylim(*ylim)
    for ax in list(axes.flat)[len(faults) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _mttd(rows: list[dict]) -> float:
    t = [_num(r["ttd_s"]) for r in rows if int(r["detected"])]
    return float(np.mean(t)) if t else float("nan")


def _rate(rows: list[dict]) -> float:
    return float(np.mean([int(r["detected"]) for r in rows]))


def plot_ttd(rows: list[dict], path: Path) -> None:
    """Mean time to detection per fault and severity (the form of the paper's Figure 3)."""
    # a defense that detected nothing (e.g. "none", which scores nobody) has no time to plot
    detecting = {r["defense"] for r in rows if int(r["detected"])}
    defenses = [d for d in dict.fromkeys(r["defense"] for r in rows) if d in detecting]
    title = "Mean time to detection (undetected severities left out)"
    _per_fault_grid(rows, defenses, _mttd, "MTTD (s)", (0, 62), title, path)


def plot_detection_vs_severity(rows: list[dict], path: Path) -> None:
    """Detection rate per fault against severity."""
    defenses = list(dict.fromkeys(r["defense"] for r in rows))
    _per_fault_grid(rows, defenses, _rate, "detection rate", (-0.05, 1.05), None, path)


def plot_traces(traces: list[dict], path: Path, window_s: float = 60.0) -> None:
    """Trust traces of target and honest participants around the fault start."""
    traces = list({t["test_id"]: t for t in traces}.values())  # last copy of each test
    scored = [
        t for t in traces if any(v is not None for s in t["scores"].values() for v in s)
    ]  # a defense without scores ("none") has nothing to draw
    if not scored:
        return
    defenses = list(dict.fromkeys(t["defense"] for t in scored))
    faults = sorted({t["fault"] for t in scored}, key=_order)[:15]
    by_key = {(t["fault"], t["defense"]): t for t in scored}
    cols = len(defenses)
    nrows = len(faults)
    fig, axes = plt.subplots(nrows, cols, figsize=(5 * cols, 2.4 * nrows), squeeze=False)
    cells = [
        (axes[i, j], by_key.get((f, d)))
        for i, f in enumerate(faults)
        for j, d in enumerate(defenses)
    ]
    for ax, tr in cells:
        if tr is None:
            ax.axis("off")
            continue
        t = np.array(tr["times"])
        start = tr["start_s"]
        sel = (t >= start - 60) & (t <= start + window_s + 5)
        for agent, scores in tr["scores"].items():
            s = np.array([np.nan if v is None else v for v in scores], float)
            target = agent in tr["targets"]
            ax.plot(
                t[sel],
                s[sel],
                lw=2 if target else 0.8,
                color="tab:red" if target else "0.6",
                label="target" if target and agent == tr["targets"][0] else None,
            )
            rej = np.array(tr["rejected"][agent])[sel]
            if rej.any():
                top = np.nanmax(s[sel]) if np.isfinite(s[sel]).any() else 1.0
                label = "rejected" if target else None
                ax.plot(t[sel][rej], np.full(rej.sum(), top), "kx", ms=4, label=label)
        ax.axvline(start, color="k", ls="--", lw=0.8)
        ax.set_title(f"{tr['defense']} {tr['fault']} @ {tr['severity']:g}", fontsize=9)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("trust score")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_sweep(rows: list[dict], path: Path) -> dict:
    """Detection rate against false-alarm rate as the detection ratio moves (beyond the paper)."""
    thresholds = np.unique(np.concatenate([np.linspace(1.01, 2.0, 50), [1.2, 1.25, 2.5, 3, 5, 10]]))
    sweep = threshold_sweep(rows, thresholds)
    fig, ax = plt.subplots(figsize=(5, 4))
    for d, s in sweep.items():
        # the paper's rule in the defense's direction: a rise to 1.2x, or a fall to 0.8x
        falls = score_direction_of(d) is ScoreDirection.LOWER_IS_WORSE
        paper = 1.0 / PAPER_FALL if falls else PAPER_RATIO
        i = int(np.argmin(np.abs(np.array(s["threshold"]) - paper)))
        for key, style, label in (
            ("false_alarm_rate_fault_free", "--", "fault-free"),
            ("false_alarm_rate_under_fault", "-", "under a fault"),
        ):
            fa = np.array(s[key], float)
            if np.isnan(fa).all():
                continue
            ax.plot(fa, s["detection_rate"], style, color=COLORS.get(d), label=f"{d}, {label}")
            ax.plot(fa[i], s["detection_rate"][i], "o", color=COLORS.get(d))
    ax.set_xlabel("false-alarm rate (honest participant-tests)")
    ax.set_ylabel("detection rate")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("Threshold sweep (dots: the paper's rules)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return sweep
