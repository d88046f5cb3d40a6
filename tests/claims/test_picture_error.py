"""``picture_error`` (docs/evaluation.md, "RMSE"): Hungarian matching with a 4 m gate, ghosts and
missed vehicles counted apart, on pictures whose answer is known by hand."""

from __future__ import annotations

import math

import numpy as np

from conclave_env.defense.base import FusedTracks
from conclave_env.env.outcome import MATCH_GATE_M, picture_error


def fused(*xy) -> FusedTracks:
    p = np.array(xy, float).reshape(-1, 2)
    return FusedTracks(p, np.tile(np.eye(2), (len(p), 1, 1)), np.zeros_like(p))


TRUTH = np.array([[0.0, 0.0], [20.0, 0.0], [40.0, 0.0], [60.0, 0.0]])
SEEN = np.array([True, True, True, False])  # the vehicle at x = 60 m was seen by no one


def test_rmse_over_matched_tracks():
    e = picture_error(fused([1, 0], [20, 2]), TRUTH, SEEN)
    assert e.matched == 2 and e.ghosts == 0 and e.missed == 1  # x = 40 m is missing
    assert e.rmse_m == math.sqrt((1**2 + 2**2) / 2)


def test_hungarian_not_greedy():
    """Nearest-first matching would pair the track at 3.9 m with the vehicle at 5 m (1.1 m) and
    leave the track at 8.5 m and the vehicle at 0 m unmatched; the optimal assignment within
    the gate matches both."""
    truth = np.array([[0.0, 0.0], [5.0, 0.0]])
    e = picture_error(fused([3.9, 0], [8.5, 0]), truth, np.array([True, True]))
    assert e.matched == 2 and e.ghosts == 0 and e.missed == 0
    assert np.isclose(e.rmse_m, math.sqrt((3.9**2 + 3.5**2) / 2))


def test_gate_and_ghosts():
    just_in = MATCH_GATE_M - 1e-6
    e = picture_error(fused([just_in, 0], [20, MATCH_GATE_M + 0.5]), TRUTH, SEEN)
    assert e.matched == 1 and e.ghosts == 1 and e.missed == 2
    assert np.isclose(e.rmse_m, just_in)


def test_track_near_an_unseen_vehicle_is_no_ghost():
    e = picture_error(fused([0, 0], [60.5, 0]), TRUTH, SEEN)
    assert e.matched == 1 and e.ghosts == 0 and e.missed == 2


def test_empty_pictures():
    e = picture_error(FusedTracks.empty(), TRUTH, SEEN)
    assert math.isnan(e.rmse_m) and e.matched == 0 and e.ghosts == 0 and e.missed == 3
    e = picture_error(fused([5, 5], [100, 100]), TRUTH, np.zeros(4, bool))
    assert math.isnan(e.rmse_m) and e.ghosts == 2 and e.missed == 0
