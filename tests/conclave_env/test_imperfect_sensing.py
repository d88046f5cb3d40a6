"""Imperfect honest sensing (the default): how real sensors depart from their registered model."""

from __future__ import annotations

import numpy as np
import pytest
from test_sensing import window_of

from conclave_env.config import ScenarioConfig
from conclave_env.errors import ConfigError
from conclave_env.sensing import imperfect as imp
from conclave_env.sensing.covariance import mahalanobis2
from conclave_env.sensing.pipeline import SensingPipeline

TARGETS = [(0, 0)] + [(10 + 7 * i, (-1) ** i * (3 + 2 * i)) for i in range(6)]


def pipeline(sensing: str) -> SensingPipeline:
    cfg = ScenarioConfig.create(n_cavs=1, n_cis=0, detection_probability=1.0, sensing=sensing)
    return SensingPipeline(cfg)


def detection_m2(sensing: str, rounds: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    pipe = pipeline(sensing)
    window = window_of(TARGETS)
    values, n_det, n_tracks = [], 0, 0
    for r in range(rounds):
        run = pipe.run(r, window, rng)
        d = run.detections
        values.append(mahalanobis2(d.true_error[d.detected], d.covariance[d.detected]))
        n_det += int(d.detected.sum())
        n_tracks += len(run.reports["cav_0"].tracks)
    return np.concatenate(values), pipe, n_det, n_tracks


def test_default_is_imperfect_and_bad_values_are_named() -> None:
    assert ScenarioConfig.create().sensing == "imperfect"
    with pytest.raises(ConfigError, match="sensing"):
        ScenarioConfig.create(sensing="perfect")


def test_imperfect_sensors_depart_from_their_registered_model() -> None:
    """Ideal: squared Mahalanobis error averages 2 (chi-square 2). Imperfect: the episode's
    scale, the outliers and the mounting error move it, differently per episode."""
    ideal, _, _, _ = detection_m2("ideal", 100)
    assert abs(ideal.mean() - 2.0) < 0.2
    means = []
    for seed in range(4):
        m2, pipe, _, _ = detection_m2("imperfect", 100, seed)
        k = pipe.imperfections.noise_scale
        lo, hi = imp.NOISE_SCALE
        assert ((k >= lo) & (k <= hi)).all()
        assert (np.abs(pipe.imperfections.yaw) <= np.radians(imp.EXTRINSIC_YAW_DEG)).all()
        means.append(m2.mean())
    assert max(means) / min(means) > 1.3  # episodes differ
    assert max(abs(np.array(means) - 2.0)) > 0.4  # and are not the registered model


def test_clutter_and_dropouts_change_what_is_reported() -> None:
    _, _, det_ideal, tracks_ideal = detection_m2("ideal", 200)
    _, _, det_real, tracks_real = detection_m2("imperfect", 200)
    assert det_real < det_ideal  # round dropouts remove true detections
    # clutter adds tracks beyond the true ones (about 0.02 x 2 sensors x 2 live frames)
    excess = tracks_real - tracks_ideal * det_real / det_ideal
    assert excess > 0.02 * 200


def test_imperfect_is_seeded() -> None:
    window = window_of(TARGETS)
    r1 = pipeline("imperfect").run(0, window, np.random.default_rng(6)).reports["cav_0"]
    r2 = pipeline("imperfect").run(0, window, np.random.default_rng(6)).reports["cav_0"]
    np.testing.assert_array_equal(r1.tracks.position, r2.tracks.position)


#: vehicles ahead on distinct bearings (none hides another), in both sensors' FOV and range
AHEAD = [(0.0, 0.0)] + [
    (d * np.cos(np.radians(a)), d * np.sin(np.radians(a)))
    for d, a in [(15, -50), (20, -25), (25, 0), (30, 25), (35, 50), (42, 12)]
]


def detection_errors(seed: int, rounds: int = 100):
    """(rounds, frames, sensors, vehicles, 2) true errors of the LIDAR and camera detections of
    static vehicles ahead, and the episode's imperfections."""
    pipe = pipeline("imperfect")
    rng = np.random.default_rng(seed)
    window = window_of(AHEAD)
    errs, dets = [], []
    for r in range(rounds):
        d = pipe.run(r, window, rng).detections
        errs.append(d.true_error)
        dets.append(d.detected)
    return np.array(errs), np.array(dets), pipe


def test_static_mounting_error_biases_each_sensor_by_its_drawn_yaw() -> None:
    """The per-episode mounting yaw is drawn (not zero) and applied: a sensor turned by yaw but
    believed straight sees a static vehicle at range d displaced by about -d x sin(yaw) across
    its bearing, the same in every round."""
    errs, dets, pipe = detection_errors(seed=3)
    yaw = pipe.imperfections.yaw
    assert np.abs(yaw).max() > np.radians(0.1)
    target = np.array(AHEAD[-1], float)  # the farthest vehicle, about 42 m ahead
    d = np.hypot(*target)
    normal = np.array([-target[1], target[0]]) / d  # across the bearing, counter-clockwise
    for s in range(2):
        seen = dets[:, :, s, -1]
        cross = errs[:, :, s, -1][seen] @ normal
        assert seen.sum() > 200
        assert abs(cross.mean() + d * np.sin(yaw[s])) < 0.1, (s, cross.mean(), d * yaw[s])


def test_heavy_tails_beyond_the_gaussian() -> None:
    """About OUTLIER_P of the detections are drawn at OUTLIER_SCALE x their deviation: with the
    static bias removed and the episode's noise scale divided out, the squared Mahalanobis
    error exceeds the Gaussian's 0.999 quantile (13.8) far more often than 0.1 %."""
    errs, dets, pipe = detection_errors(seed=5)
    tails, n = 0, 0
    # the registered covariances (static scene: the same every round)
    cov = pipeline("imperfect").run(0, window_of(AHEAD), np.random.default_rng(0))
    cov = cov.detections.covariance
    for s in range(2):
        for v in range(1, len(AHEAD)):
            seen = dets[:, :, s, v]
            e = errs[:, :, s, v][seen]
            e = e - e.mean(axis=0)  # the static mounting bias out
            k = pipe.imperfections.noise_scale[s]
            c = np.broadcast_to(cov[0, s, v] * k**2, (len(e), 2, 2))
            m2 = mahalanobis2(e, c)
            tails += int((m2 > 13.8).sum())
            n += len(e)
    assert n > 5000
    assert tails / n > 0.007, tails / n  # 3 % at 3x: about 1.4 %; a Gaussian: 0.1 %


def test_timestamp_jitter_moves_detections_along_the_velocity() -> None:
    velocity = np.tile([[[20.0, 0.0]]], (5000, 1, 1))  # (F, N=1, 2): 20 m/s along x
    off = imp.jitter_offset(np.random.default_rng(2), velocity, 1)  # (F, S=1, N=1, 2)
    assert np.all(off[..., 1] == 0.0)
    assert abs(off[..., 0].std() - 20.0 * imp.JITTER_S) < 0.02 * 20.0 * imp.JITTER_S * 5
