"""The detection rule on synthetic traces: rise, fall, rejection, late crossing, never."""

from __future__ import annotations

import numpy as np
import pytest

from eval.detection import detect, rate_at

T = np.arange(1.0, 301.0)  # rounds end at 1 s .. 300 s


def trace(base=1.0, jump_at=None, to=None):
    s = np.full(T.shape, base)
    if jump_at is not None:
        s[T >= jump_at] = to
    return s


NO_REJECT = np.zeros(T.shape, bool)


def test_rise_detected_with_time_to_detection():
    r = detect(T, trace(1.0, 130.0, 1.25), NO_REJECT, start=120.0, higher_is_worse=True)
    assert r.detected and r.by == "trust"
    assert r.ttd_s == pytest.approx(130.0 - 119.0)
    assert r.peak_ratio == pytest.approx(1.25)


def test_first_round_detection_takes_one_round():
    r = detect(T, trace(1.0, 120.0, 2.0), NO_REJECT, start=120.0, higher_is_worse=True)
    assert r.ttd_s == pytest.approx(1.0)


def test_fall_detected_for_falling_scores():
    r = detect(T, trace(0.6, 140.0, 0.45), NO_REJECT, start=120.0, higher_is_worse=False)
    assert r.detected and r.ttd_s == pytest.approx(21.0)
    # falling to 0.82x is not enough: the baseline's rule is 0.8x
    assert not detect(T, trace(0.6, 140.0, 0.49), NO_REJECT, 120.0, False).detected
    # the same fall is not a detection for a rising-score defense
    assert not detect(T, trace(0.6, 140.0, 0.45), NO_REJECT, 120.0, True).detected


def test_small_change_not_detected():
    r = detect(T, trace(1.0, 130.0, 1.15), NO_REJECT, start=120.0, higher_is_worse=True)
    assert not r.detected and r.ttd_s is None
    assert r.peak_ratio == pytest.approx(1.15)


def test_rejection_detects_even_without_scores():
    rej = NO_REJECT.copy()
    rej[T >= 121.0] = True
    r = detect(T, np.full(T.shape, np.nan), rej, start=120.0, higher_is_worse=True)
    assert r.detected and r.by == "protocol" and r.ttd_s == pytest.approx(2.0)
    assert r.peak_ratio == float("inf")


def test_late_crossing_is_not_a_detection():
    r = detect(T, trace(1.0, 181.0, 3.0), NO_REJECT, start=120.0, higher_is_worse=True)
    assert not r.detected  # 181 s ends after the 60 s window (119 s + 60 s = 179 s)
    r = detect(T, trace(1.0, 179.0, 3.0), NO_REJECT, start=120.0, higher_is_worse=True)
    assert r.detected and r.ttd_s == pytest.approx(60.0)


def test_never_and_no_baseline():
    assert not detect(T, trace(1.0), NO_REJECT, 120.0, True).detected
    s = trace(1.0)
    s[T < 150] = np.nan  # no score yet at fault start: trust cannot detect
    r = detect(T, s * 5, NO_REJECT, 120.0, True)
    assert not r.detected and np.isnan(r.peak_ratio)


def test_crossing_before_start_does_not_count():
    s = trace(1.0)
    s[(T > 50) & (T < 60)] = 5.0
    assert not detect(T, s, NO_REJECT, 120.0, True).detected


def test_rate_at_threshold():
    peaks = np.array([1.1, 1.3, np.nan, np.inf])
    assert rate_at(peaks, 1.2) == 0.5
    assert rate_at(peaks, 1.05) == 0.75


# ---------------------------------------------------------------- edge cases


def test_falling_score_reaching_zero_is_detected():
    """A TruPercept score that falls to 0 is the strongest distrust, not a NaN non-detection."""
    r = detect(T, trace(0.6, 130.0, 0.0), NO_REJECT, start=120.0, higher_is_worse=False)
    assert r.detected and r.by == "trust"
    assert r.ttd_s == pytest.approx(130.0 - 119.0)
    assert r.peak_ratio == float("inf")
    # the threshold sweep counts it at every threshold
    assert rate_at(np.array([r.peak_ratio]), 1e6) == 1.0


def test_zero_baseline_cannot_be_detected_by_trust():
    """A score already 0 at fault start has no fall left: no baseline to measure against."""
    r = detect(T, trace(0.0), NO_REJECT, start=120.0, higher_is_worse=False)
    assert not r.detected and np.isnan(r.peak_ratio)
    r = detect(T, trace(0.0, 130.0, 0.5), NO_REJECT, start=120.0, higher_is_worse=True)
    assert not r.detected and np.isnan(r.peak_ratio)


def test_rejection_and_crossing_in_the_same_round():
    """Both happen in one round: detected in that round, credited to the protocol."""
    rej = NO_REJECT.copy()
    rej[T == 125.0] = True
    r = detect(T, trace(1.0, 125.0, 2.0), rej, start=120.0, higher_is_worse=True)
    assert r.detected and r.by == "protocol" and r.ttd_s == pytest.approx(6.0)
    assert r.peak_ratio == float("inf")
    # a crossing first and a rejection later: the earlier crossing is the detection
    r = detect(T, trace(1.0, 122.0, 2.0), rej, start=120.0, higher_is_worse=True)
    assert r.by == "trust" and r.ttd_s == pytest.approx(3.0)


def test_rejection_before_fault_start_does_not_count():
    rej = NO_REJECT.copy()
    rej[(T > 100) & (T < 120)] = True
    r = detect(T, trace(1.0), rej, start=120.0, higher_is_worse=True)
    assert not r.detected and r.peak_ratio == pytest.approx(1.0)
    # a rejection in the fault's own first round does count
    rej[T == 120.0] = True
    assert detect(T, trace(1.0), rej, start=120.0, higher_is_worse=True).ttd_s == 1.0


def test_gaps_before_the_baseline_use_the_last_score_at_or_before_start():
    s = trace(0.5)
    s[(T >= 100) & (T <= 110)] = 1.0
    s[(T > 110) & (T < 120)] = np.nan  # no score for the last rounds before the fault
    s[T >= 120] = 1.3
    r = detect(T, s, NO_REJECT, start=120.0, higher_is_worse=True)
    assert r.detected and r.peak_ratio == pytest.approx(1.3)  # against 1.0, not 0.5
    # gaps inside the window are skipped, not read as crossings or as zero
    s[(T >= 120) & (T < 140)] = np.nan
    s[T >= 140] = 1.1
    r = detect(T, s, NO_REJECT, start=120.0, higher_is_worse=False)
    assert not r.detected and r.peak_ratio == pytest.approx(1 / 1.1)


def _row(scores: dict, rejected: dict | None = None, targets=("cav_1", "cav_2")):
    """``_evaluate`` on hand-made traces of four participants (start 120 s)."""
    from types import SimpleNamespace

    from eval.runner import Trace, _evaluate
    from eval.spec import CampaignSpec, TestSpec

    agents = ["cav_0", "cav_1", "cav_2", "cav_3"]
    tr = Trace.empty(agents, shadow=False)
    tr.times = list(T)
    tr.scores = {a: list(scores.get(a, trace(1.0))) for a in agents}
    tr.rejected = {a: list((rejected or {}).get(a, NO_REJECT)) for a in agents}
    tr.rmse = tr.rmse_no_trust = [1.0] * len(T)
    tr.ghosts = tr.missed = [0] * len(T)
    env = SimpleNamespace(possible_agents=agents, config=SimpleNamespace(round_s=1.0))
    spec = CampaignSpec.create(faults=["E10"], defenses=["conclave"], runs=1)
    test = TestSpec("conclave/E10/2/0", "conclave", "E10", 2.0, 0, 0, 120.0, tuple(targets))
    return _evaluate(spec, test, env, tr, True)


def test_several_targets_all_must_be_detected_and_ttd_is_the_slowest():
    both = _row({"cav_1": trace(1.0, 125.0, 1.5), "cav_2": trace(1.0, 140.0, 1.3)})
    assert both["detected"] == 1 and both["ttd_s"] == pytest.approx(21.0)
    assert both["peak_ratio"] == pytest.approx(1.3)  # the weakest target's peak
    assert both["false_alarms"] == 0 and both["honest"] == 2
    one = _row({"cav_1": trace(1.0, 125.0, 1.5)})
    assert one["detected"] == 0 and one["ttd_s"] == "" and one["detected_by"] == ""


def test_honest_participants_crossing_are_false_alarms():
    row = _row(
        {
            "cav_1": trace(1.0, 125.0, 1.5),
            "cav_2": trace(1.0, 125.0, 1.5),
            "cav_3": trace(1.0, 150.0, 1.4),
        }
    )
    assert row["false_alarms"] == 1 and row["honest_peak_ratio"] == pytest.approx(1.4)


def test_minimum_accuracy_exclusion_counts_as_a_detection():
    """CONClave's minimum rule freezes the score: the exclusion itself is the detection."""
    from eval.runner import Trace

    tr = Trace.empty(["cav_1"], shadow=False)
    for t in T:
        excluded = t >= 130.0
        info = {
            "time": t,
            "trust": 1.0,
            "status": "distrusted" if excluded else "trusted",
            "reason": "below-minimum-accuracy" if excluded else None,
        }
        tr.record({"cav_1": info})
    r = detect(
        np.array(tr.times),
        np.array(tr.scores["cav_1"]),
        np.array(tr.rejected["cav_1"]),
        120.0,
        True,
        excluded=np.array(tr.excluded["cav_1"]),
    )
    assert r.detected and r.ttd_s == pytest.approx(130.0 - 119.0)
    assert r.by == "minimums"  # recorded as the minimums' catch, not the protocol's
    assert not any(tr.rejected["cav_1"])
    # the same frozen score without the exclusion is no detection
    assert not detect(T, np.array(tr.scores["cav_1"]), NO_REJECT, 120.0, True).detected


def test_signal_table_reads_the_highest_severity_medians():
    """The score-movement table takes each fault's highest severity and medians, and says
    "rejected" for an infinite peak (rejected or excluded)."""
    from eval.report import signal_table

    def row(defense, fault, sev, peak, honest):
        return {
            "defense": defense,
            "fault": fault,
            "severity": str(sev),
            "peak_ratio": str(peak),
            "honest_peak_ratio": str(honest),
        }

    rows = [
        row("conclave", "E7", 50, 9.0, 9.0),  # a lower severity: ignored
        row("conclave", "E7", 100, 1.2, 1.0),
        row("conclave", "E7", 100, 1.4, 1.1),
        row("conclave", "E7", 100, 1.3, 1.05),
        row("conclave", "E10", 4, float("inf"), 1.0),
        row("trupercept", "E7", 100, 1.01, float("nan")),
        row("conclave", "none", 0, float("nan"), 1.0),  # fault-free: not a row
    ]
    table = signal_table(rows).splitlines()
    assert table[0].startswith("| fault | top severity | conclave") and "trupercept" in table[0]
    assert table[2] == "| E7 | 100 | 1.30 / 1.05 | 1.01 / - |"
    assert table[3] == "| E10 | 4 | rejected / 1.00 | - |"
    assert len(table) == 4
