"""summary.json: per defense, per fault class and per fault id, plus the false-alarm rate."""

from __future__ import annotations

import math

import numpy as np

from attacks.catalogue import FAULT_CLASSES
from eval.detection import rate_at

#: Detection rates the paper reports (abstract), per class, for reference in the report. The
#: paper's results section swaps TruPercept's injection/removal and software figures (34 % for
#: E4-E6, 32.6 % for E7-E9); report.md says so.
PAPER_RATES = {
    "conclave": {
        "sensor_extrinsics": 0.967,
        "injection_removal": 0.673,
        "software": 0.835,
        "communication": 1.0,
    },
    "trupercept": {
        "sensor_extrinsics": 0.296,
        "injection_removal": 0.326,
        "software": 0.34,
        "communication": 0.196,
    },
}


def _num(value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return float("nan")
    return v


def _clean(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), 6)


#: the mechanisms a detection is attributed to (``detected_by``), "none" for a miss
MECHANISMS = ("trust", "minimums", "protocol", "none")


def mechanism(row: dict) -> str:
    """The mechanism that caught the test's targets: the first one listed in ``detected_by``
    by precedence protocol > minimums > trust, "none" when not detected."""
    if not int(row["detected"]):
        return "none"
    by = set(str(row.get("detected_by") or "").split(","))
    for m in ("protocol", "minimums", "trust"):
        if m in by:
            return m
    return "trust"


def _block(rows: list[dict]) -> dict:
    tests = len(rows)
    detected = [r for r in rows if int(r["detected"])]
    ttd = [_num(r["ttd_s"]) for r in detected]
    rmse = [_num(r["rmse_m"]) for r in rows]
    rmse = [x for x in rmse if math.isfinite(x)]
    bare = [_num(r.get("rmse_no_trust_m")) for r in rows]
    bare = [x for x in bare if math.isfinite(x)]
    return {
        "tests": tests,
        "detected": len(detected),
        "detection_rate": _clean(len(detected) / tests) if tests else None,
        "mttd_s": _clean(float(np.mean(ttd))) if ttd else None,
        "rmse_m": _clean(float(np.mean(rmse))) if rmse else None,
        "rmse_no_trust_m": _clean(float(np.mean(bare))) if bare else None,
        "by": {m: sum(mechanism(r) == m for r in rows) for m in MECHANISMS},
    }


def false_alarm_rate(rows: list[dict]) -> float | None:
    """Honest participant-tests where the rule fired, over all honest participant-tests."""
    honest = sum(int(r["honest"]) for r in rows)
    alarms = sum(int(r["false_alarms"]) for r in rows)
    return _clean(alarms / honest) if honest else None


def summarize(rows: list[dict], config: dict) -> dict:
    """The summary.json document."""
    out = {"defenses": {}, "config": config}
    present = list(dict.fromkeys(r["defense"] for r in rows))
    order = [d for d in config.get("defenses", []) if d in present]
    for defense in order + [d for d in present if d not in order]:
        mine = [r for r in rows if r["defense"] == defense]
        faulty = [r for r in mine if r["fault"] != "none"]
        classes = {
            c: _block([r for r in faulty if r["fault_class"] == c])
            for c in FAULT_CLASSES
            if any(r["fault_class"] == c for r in faulty)
        }
        faults = {}
        for f in dict.fromkeys(r["fault"] for r in faulty):
            block = _block([r for r in faulty if r["fault"] == f])
            block["severities"] = {
                s: _block([r for r in faulty if r["fault"] == f and r["severity"] == s])
                for s in dict.fromkeys(r["severity"] for r in faulty if r["fault"] == f)
            }
            faults[f] = block
        fault_free = [r for r in mine if r["fault"] == "none"]
        out["defenses"][defense] = {
            "false_alarm_rate_under_fault": false_alarm_rate(faulty),
            "classes": classes,
            "faults": faults,
            "all": _block(faulty),
            "false_alarm_rate": false_alarm_rate(mine),
            "false_alarm_rate_fault_free": false_alarm_rate(fault_free),
            "fault_free_tests": len(fault_free),
        }
    return out


def honest_peaks(row: dict) -> list[float]:
    """Every honest participant's peak deviation in the test (older results: the largest)."""
    text = str(row.get("honest_peaks") or "").split()
    if text:
        return [_num(x) for x in text]
    return [_num(row["honest_peak_ratio"])] if int(row["honest"]) else []


def threshold_sweep(rows: list[dict], thresholds: np.ndarray) -> dict[str, dict[str, list]]:
    """Detection rate and false-alarm rates as the ratio threshold moves, per defense.

    False alarms are counted per honest participant-test, as in the table: over all tests
    (``false_alarm_rate``), fault-free tests and tests under a fault.
    """
    out = {}
    for defense in dict.fromkeys(r["defense"] for r in rows):
        mine = [r for r in rows if r["defense"] == defense]
        peaks = np.array([_num(r["peak_ratio"]) for r in mine if r["fault"] != "none"])
        free = np.array([p for r in mine if r["fault"] == "none" for p in honest_peaks(r)])
        under = np.array([p for r in mine if r["fault"] != "none" for p in honest_peaks(r)])
        every = np.concatenate([free, under])
        out[defense] = {
            "threshold": thresholds.tolist(),
            "detection_rate": [rate_at(peaks, t) for t in thresholds],
            "false_alarm_rate": [rate_at(every, t) for t in thresholds],
            "false_alarm_rate_fault_free": [rate_at(free, t) for t in thresholds],
            "false_alarm_rate_under_fault": [rate_at(under, t) for t in thresholds],
        }
    return out
