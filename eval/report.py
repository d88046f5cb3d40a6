"""report.md and the per-class table, rebuilt from results.csv alone."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from attacks.catalogue import CATALOGUE, FAULT_CLASSES
from conclave_env.io import atomic_write_text
from eval.store import SPEC, load_rows, load_traces
from eval.summary import MECHANISMS, PAPER_RATES, summarize


def fault_order(fault_id: str) -> int:
    """E1 < E2 < ... < E14 < anything else (the learned attacker)."""
    return int(fault_id[1:]) if fault_id[1:].isdigit() else 99


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _s(x) -> str:
    return "-" if x is None else f"{x:.1f}"


def _m(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def class_table(summary: dict) -> str:
    """The per-class table: detection rate, MTTD, RMSE per defense, the paper's rates beside."""
    defenses = list(summary["defenses"])
    head = (
        "| class | "
        + " | ".join(f"{d} rate | {d} MTTD s | {d} RMSE m (no trust)" for d in defenses)
        + " | paper CONClave | paper TruPercept |"
    )
    sep = "|---" * (1 + 3 * len(defenses) + 2) + "|"
    lines = [head, sep]
    for c in FAULT_CLASSES:
        cells = []
        present = False
        for d in defenses:
            b = summary["defenses"][d]["classes"].get(c)
            present |= b is not None
            b = b or {}
            cells += [
                f"{_pct(b.get('detection_rate'))} ({b.get('detected', 0)}/{b.get('tests', 0)})",
                _s(b.get("mttd_s")),
                f"{_m(b.get('rmse_m'))} ({_m(b.get('rmse_no_trust_m'))})",
            ]
        if not present:
            continue
        paper = [_pct(PAPER_RATES["conclave"][c]), _pct(PAPER_RATES["trupercept"][c])]
        lines.append(f"| {c} | " + " | ".join(cells + paper) + " |")
    lines.append("")
    lines.append(
        "False alarms (the same rule on honest participants, per honest participant-test):"
    )
    for d in defenses:
        block = summary["defenses"][d]
        lines.append(
            f"- {d}: fault-free {_pct(block.get('false_alarm_rate_fault_free'))}, "
            f"under a fault in another participant "
            f"{_pct(block.get('false_alarm_rate_under_fault'))}, "
            f"all {_pct(block['false_alarm_rate'])}"
        )
    return "\n".join(lines)


def mechanism_table(summary: dict) -> str:
    """Per defense and fault class: the share of tests each mechanism caught."""
    defenses = list(summary["defenses"])
    head = "| class | " + " | ".join(f"{d}: {', '.join(MECHANISMS)}" for d in defenses) + " |"
    lines = [head, "|---" * (1 + len(defenses)) + "|"]
    for c in FAULT_CLASSES:
        cells, present = [], False
        for d in defenses:
            b = summary["defenses"][d]["classes"].get(c)
            present |= b is not None
            by, n = (b or {}).get("by", {}), (b or {}).get("tests", 0)
            cells.append(" / ".join(_pct(by.get(m, 0) / n) if n else "-" for m in MECHANISMS))
        if present:
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def console_table(summary: dict) -> str:
    """The per-class detection table for the terminal."""
    defenses = list(summary["defenses"])
    width = 22
    out = [f"{'fault class':<20}" + "".join(f"{d:>{width}}" for d in defenses)]
    for c in FAULT_CLASSES:
        row = f"{c:<20}"
        present = False
        for d in defenses:
            b = summary["defenses"][d]["classes"].get(c)
            if b:
                present = True
                mttd = "" if b["mttd_s"] is None else f" {b['mttd_s']:.0f}s"
                cell = f"{_pct(b['detection_rate'])} {b['detected']}/{b['tests']}{mttd}"
                row += f"{cell:>{width}}"
            else:
                row += f"{'-':>{width}}"
        if present:
            out.append(row)
    out.append(
        f"{'false alarms':<20}"
        + "".join(f"{_pct(summary['defenses'][d]['false_alarm_rate']):>{width}}" for d in defenses)
    )
    return "\n".join(out)


def fault_table(summary: dict) -> str:
    defenses = list(summary["defenses"])
    head = "| fault | name | " + " | ".join(f"{d} rate | {d} MTTD s" for d in defenses) + " |"
    lines = [head, "|---" * (2 + 2 * len(defenses)) + "|"]
    faults = list(dict.fromkeys(f for d in defenses for f in summary["defenses"][d]["faults"]))
    for f in sorted(faults, key=fault_order):
        cells = []
        for d in defenses:
            b = summary["defenses"][d]["faults"].get(f, {})
            rate = f"{_pct(b.get('detection_rate'))} ({b.get('detected', 0)}/{b.get('tests', 0)})"
            cells += [rate, _s(b.get("mttd_s"))]
        name = CATALOGUE[f].name if f in CATALOGUE else "learned attacker"
        lines.append(f"| {f} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _median(values: list[float]) -> float | None:
    """The median of the values that are not NaN (no score in the window); None if none."""
    kept = [v for v in values if v == v]
    return statistics.median(kept) if kept else None


def _ratio(x: float | None) -> str:
    if x is None:
        return "-"
    return "rejected" if x == float("inf") else f"{x:.2f}"


def signal_table(rows: list[dict]) -> str:
    """Per fault and defense at its highest severity: how far the target's score moved.

    The median over tests of the target's peak ratio within the window (its largest deviation
    from its score at fault start, in the direction the rule looks: 1.2 detects; "rejected"
    when the defense rejected or excluded it), beside the median of the largest honest
    participant's: a fault whose target moves no more than the honest participants gives the
    score no signal at all, whatever the threshold.
    """
    defenses = list(dict.fromkeys(r["defense"] for r in rows))
    by: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        if r["fault"] != "none":
            by.setdefault((r["fault"], r["defense"]), []).append(r)
    head = (
        "| fault | top severity | "
        + " | ".join(f"{d}: target / largest honest" for d in defenses)
        + " |"
    )
    lines = [head, "|---" * (2 + len(defenses)) + "|"]
    faults = sorted({f for f, _ in by}, key=fault_order)
    for f in faults:
        cells, top = [], None
        for d in defenses:
            tests = by.get((f, d), [])
            if not tests:
                cells.append("-")
                continue
            top = max(float(r["severity"]) for r in tests)
            at = [r for r in tests if float(r["severity"]) == top]
            target = _median([float(r["peak_ratio"]) for r in at])
            honest = _median([float(r["honest_peak_ratio"]) for r in at])
            cells.append(f"{_ratio(target)} / {_ratio(honest)}")
        lines.append(f"| {f} | {top:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _write(path: Path, text: str) -> None:
    atomic_write_text(path, text)


def build_report(folder: Path) -> dict:
    """Rebuild summary.json, report.md and the plots from the folder's results.csv."""
    folder = Path(folder)
    rows = load_rows(folder)
    if not rows:
        raise FileNotFoundError(f"{folder / 'results.csv'}: no results to report")
    spec_path = folder / SPEC
    config = json.loads(spec_path.read_text())["spec"] if spec_path.exists() else {}
    summary = summarize(rows, config)
    # matplotlib on use: campaign workers import this module and never draw (about 50 MB each)
    from eval.plots import plot_detection_vs_severity, plot_sweep, plot_traces, plot_ttd

    plot_ttd(rows, folder / "ttd_per_fault.png")
    plot_detection_vs_severity(rows, folder / "detection_vs_severity.png")
    plot_traces(load_traces(folder), folder / "trust_traces.png")
    sweep = plot_sweep(rows, folder / "threshold_sweep.png")
    summary["threshold_sweep"] = sweep
    _write(folder / "summary.json", json.dumps(summary, indent=1))
    wall = sum(float(r.get("wall_s") or 0) for r in rows)
    n_fault = sum(r["fault"] != "none" for r in rows)
    n_free = len(rows) - n_fault
    names = ", ".join(summary["defenses"])
    scenario = config.get("scenario") or {}
    setting = "".join(f", {k} {v}" for k, v in sorted(scenario.items()))
    for fault, opts in sorted((config.get("fault_options") or {}).items()):  # the readings
        setting += "".join(f", {fault} {k}={v}" for k, v in sorted(opts.items()))
    report = f"""# conclave-env evaluation campaign

Protocol: **{config.get("protocol", "?")}**, {len(rows)} tests ({n_fault} with a fault,
{n_free} fault-free), defenses: {names}, seed {config.get("seed", "?")}{setting}.
Detection (the paper's rule): the target's trust score crosses 1.2x its value at fault start
(CONClave's rises; TruPercept's falls to 0.8x) within 60 s, or the defense rejects it. With
several targets, every target must be detected. False alarm: the same rule on an honest
participant. RMSE: fused position error after the fault start, over matched tracks; in
brackets, the same agreed reports fused without trust (JPDA/UKF, NoTrust).
Test compute time: {wall:.0f} s.

## Per fault class

{class_table(summary)}

The paper's TruPercept figures disagree between its abstract and its results section: the
abstract gives 32.6 % (injection/removal) and 34 % (software), section 5 gives 34 % for E4-E6 and
32.6 % for E7-E9. The table quotes the abstract.

## Which mechanism caught each test

Share of tests per class detected first by CONClave's trust score (`trust`), by the trust
stage's minimum-accuracy rules (`minimums`: reported error above the registered sensors', or
the floor against under-reporting), by the protocol (`protocol`: rejected by authentication or
consensus), or missed (`none`).

{mechanism_table(summary)}

## Per fault

{fault_table(summary)}

## How far the scores moved (highest severity)

Median over the tests at each fault's highest severity of the target's peak ratio in the 60 s
window (the rule detects at 1.2; "rejected": rejected or excluded), beside the median of the
largest honest participant's peak ratio in the same tests. Where the two are alike, the
defense's score carries no signal of that fault.

{signal_table(rows)}

## Plots

- Time to detection per fault and severity (the paper's Figure 3): ![ttd](ttd_per_fault.png)
- Detection rate against severity: ![severity](detection_vs_severity.png)
- Trust traces around a fault (run 0, highest severity): ![traces](trust_traces.png)
- Detection rate against false-alarm rate as the threshold moves: ![sweep](threshold_sweep.png)
"""
    _write(folder / "report.md", report)
    return summary
