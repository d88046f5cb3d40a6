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
