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
