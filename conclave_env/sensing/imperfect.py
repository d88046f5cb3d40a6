"""Imperfect honest sensing: how real sensors depart from the model they registered.

The registered (parameterized) covariance of ``conclave_env.sensing.covariance`` is what every
honest participant reports and what the defense checks against. Real sensors match it only
roughly; ``ScenarioConfig(sensing="imperfect")`` (the default) draws, per participant and
episode, how its sensors really behave, and the pipeline applies it. ``sensing="ideal"`` keeps the
exact model (no extra random draws: seeded outputs are those of the ideal model).

Constants, with their sources or reasoning:

- ``NOISE_SCALE = (0.7, 1.4)``: each sensor's (and each CAV's localization) actual standard
  deviations are the registered ones times a factor drawn uniformly in this range, once per
  episode. Reasoning: the parameterized covariance is a linear fit per
  pipeline [PC]; a unit, a weather, a calibration differs from the fit by tens of percent, and
  worse more than better (the fit is made on a good day), hence the asymmetric range.
- ``EXTRINSIC_YAW_DEG = 0.5``: a static mounting yaw error per sensor, uniform within +-0.5
  degrees. Reasoning: target-based extrinsic calibration of automotive LIDAR and
  cameras is typically good to a few tenths of a degree; 0.5 degree is 0.26 m at 30 m.
- ``OUTLIER_P = 0.03``, ``OUTLIER_SCALE = 3.0``: heavy tails as a contamination mixture: a
  detection's error is drawn at 3x its (actual) standard deviation with probability 3 %
  (partial occlusion, a box fitted to part of a vehicle, a reflection). The mixture's variance is
  1.24x the core's, which belongs to the 0.7-1.4 mismatch of real sensors.
- ``CLUTTER_PER_FRAME = 0.02``: false detections per sensor and sensor frame, uniformly within the
  sensor's FOV and range (about 0.1 per sensor per 1 s round at 5 Hz). Reasoning: detectors are
  run at an operating point with a few percent false positives per frame; the participant's
  local fusion (restarted each round) reports a clutter detection of the last ``live_frames``
  frames as a track, as a real one-round tracker would.
- ``DROPOUT_P = 0.02``: misdetections beyond occlusion: each (sensor, object) pair misses the
  whole round with probability 2 % (a detector failing on one object for a while, not frame by
  frame), on top of the per-frame ``detection_probability``.
- ``JITTER_S = 0.01``: timestamp jitter, 10 ms standard deviation per sensor frame: the detection
  is where the object was at the jittered time (position error = velocity x jitter; 0.14 m at
  50 km/h). Reasoning: unsynchronised sensor clocks and driver latency over a shared time base
  are of the order of 10 ms.

[PC] Andert et al., "Accurate Cooperative Sensor Fusion by Parameterized Covariance Generation
for Sensing and Localization Pipelines in CAVs", ITSC 2022 (arXiv 2209.03306).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SENSING_MODELS = ("imperfect", "ideal")

NOISE_SCALE = (0.7, 1.4)
EXTRINSIC_YAW_DEG = 0.5
OUTLIER_P = 0.03
OUTLIER_SCALE = 3.0
CLUTTER_PER_FRAME = 0.02
DROPOUT_P = 0.02
JITTER_S = 0.01


@dataclass(frozen=True)
class Imperfections:
    """One episode's departures from the registered models, per sensor and participant."""

    noise_scale: np.ndarray  # (S,) actual / registered standard deviation
    yaw: np.ndarray  # (S,) static mounting error, radians
    localization_scale: np.ndarray  # (P,) actual / registered localization std (CAVs)

    @staticmethod
    def draw(rng: np.random.Generator, n_sensors: int, is_cav: np.ndarray) -> Imperfections:
        """Draw an episode's imperfections from ``rng``."""
        lo, hi = NOISE_SCALE
        noise = rng.uniform(lo, hi, n_sensors)
        yaw = np.radians(rng.uniform(-EXTRINSIC_YAW_DEG, EXTRINSIC_YAW_DEG, n_sensors))
        loc = np.where(is_cav, rng.uniform(lo, hi, is_cav.size), 1.0)
        return Imperfections(noise, yaw, loc)


def outlier_factor(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Per detection: 1, or ``OUTLIER_SCALE`` with probability ``OUTLIER_P``."""
    return np.where(rng.random(shape) < OUTLIER_P, OUTLIER_SCALE, 1.0)


def round_dropout(rng: np.random.Generator, n_sensors: int, n_objects: int) -> np.ndarray:
    """(S, N) True where the sensor misses the object for the whole round."""
    return rng.random((n_sensors, n_objects)) < DROPOUT_P


def jitter_offset(rng: np.random.Generator, velocity: np.ndarray, n_sensors: int) -> np.ndarray:
    """(F, S, N, 2) position offsets from timestamp jitter; ``velocity`` is (F, N, 2)."""
    dt = rng.normal(0.0, JITTER_S, (velocity.shape[0], n_sensors))
    return dt[..., None, None] * velocity[:, None, :, :]


def clutter(
    rng: np.random.Generator,
    sensor_xy: np.ndarray,
    sensor_heading: np.ndarray,
    fov: np.ndarray,
    range_m: np.ndarray,
    frame_ok: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """False detections of one round: (frame, sensor, position (K, 2)) uniform in FOV x range.

    ``sensor_xy`` (F, S, 2) and ``sensor_heading`` (F, S) are the sensors' actual poses;
    ``frame_ok`` (F, S) the frames each sensor samples.
    """
    counts = rng.poisson(CLUTTER_PER_FRAME, frame_ok.shape) * frame_ok
    f, s = np.nonzero(counts)
    reps = counts[f, s]
    f, s = np.repeat(f, reps), np.repeat(s, reps)
    bearing = sensor_heading[f, s] + rng.uniform(-0.5, 0.5, f.size) * fov[s]
    dist = range_m[s] * np.sqrt(rng.random(f.size))  # uniform over the sector's area
    xy = sensor_xy[f, s] + dist[:, None] * np.column_stack([np.cos(bearing), np.sin(bearing)])
    return f, s, xy
