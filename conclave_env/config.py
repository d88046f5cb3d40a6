"""Scenario configuration: participants, sensors, localization and traffic, validated up front.

Defaults are full scale (highway-env's intersection is full scale). ``preset="paper"`` gives the
paper rig's measured constants (docs/environment.md, measured at 1/10 scale) with every
length multiplied by ``PAPER_SCALE`` = 10 so that they apply to full-scale traffic: offsets b and
ranges scale by 10, the per-metre slopes x stay, localization slopes in speed stay (speed scales
like length).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from conclave_env.errors import ConfigError
from conclave_env.kernels import check as check_kernels
from conclave_env.participants import ParticipantInfo, SensorSpec

PAPER_SCALE = 10.0

#: Full-scale defaults, chosen to match automotive pipelines: LIDAR ~0.15 m at short range,
#: camera depth error growing ~3 % of distance.
LIDAR = SensorSpec("lidar", 360.0, 60.0, 0.0, 5.0, b_d=0.15, x_d=0.004, b_r=0.10, x_r=0.003)
FRONT_CAMERA = SensorSpec("camera", 160.0, 50.0, 0.0, 5.0, b_d=0.20, x_d=0.03, b_r=0.12, x_r=0.004)
CIS_CAMERA = SensorSpec("camera", 160.0, 60.0, 0.0, 5.0, b_d=0.20, x_d=0.02, b_r=0.10, x_r=0.003)

PAPER_LIDAR = SensorSpec(
    "lidar",
    360.0,
    15.0 * PAPER_SCALE,
    0.0,
    5.0,
    b_d=0.2464 * PAPER_SCALE,
    x_d=0.1285,
    b_r=0.19 * PAPER_SCALE,
    x_r=0.0985,
)
PAPER_CAMERA = SensorSpec(
    "camera",
    160.0,
    10.0 * PAPER_SCALE,
    0.0,
    5.0,
    b_d=0.1122 * PAPER_SCALE,
    x_d=0.2274,
    b_r=0.1517 * PAPER_SCALE,
    x_r=0.1082,
)


@dataclass(frozen=True)
class LocalizationModel:
    """Localization error, linear in speed, along (long) and across (lat) the heading."""

    b_long: float = 0.10
    x_long: float = 0.02
    b_lat: float = 0.08
    x_lat: float = 0.015

    def sigmas(self, speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sigma_long, sigma_lat) at ``speed``."""
        v = np.abs(speed)
        return self.b_long + self.x_long * v, self.b_lat + self.x_lat * v


PAPER_LOCALIZATION = LocalizationModel(0.2069 * PAPER_SCALE, 0.2796, 0.1552 * PAPER_SCALE, 0.29)
#: Infrastructure sensors are surveyed in: near-zero localization error.
CIS_LOCALIZATION = LocalizationModel(0.01, 0.0, 0.01, 0.0)


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that shapes a scenario. Build with ``ScenarioConfig.create(**kwargs)``."""

    n_cavs: int = 4
    n_cis: int = 2
    cav_sensors: tuple[SensorSpec, ...] = (FRONT_CAMERA, LIDAR)
    cis_sensors: tuple[SensorSpec, ...] = (CIS_CAMERA,)
    cav_localization: LocalizationModel = LocalizationModel()
    cis_localization: LocalizationModel = CIS_LOCALIZATION
    #: CIS mounting: (x, y) from the scene's junction centre, at its corners; each looks at the
    #: centre.
    cis_positions: tuple[tuple[float, float], ...] = ((14.0, 14.0), (-14.0, -14.0))
    round_s: float = 1.0
    frame_hz: int = 5
    max_vehicles: int = 12
    min_visibility: float = 0.5
    detection_probability: float = 0.97
    n_rays: int = 8
    #: a local track is reported if detected in the last ``live_frames`` frames of the round
    live_frames: int = 2
    #: white-noise acceleration of the local constant-velocity filter, m/s^2
    accel_noise: float = 2.0
    observed_tracks: int = 16
    #: honest sensors: "imperfect" (default: actual noise, mounting, outliers, clutter, dropouts
    #: and jitter differ from the registered model, conclave_env/sensing/imperfect.py) or
    #: "ideal" (exactly the registered model)
    sensing: str = "imperfect"
    #: the round's numeric stages: "compiled" (numba kernels), "reference" (the numpy code) or
    #: "auto" (the CONCLAVE_KERNELS environment variable, else compiled); the same verdicts
    #: either way (conclave_env/kernels), so configurations compare equal across it
    kernels: str = field(default="auto", compare=False)
    preset: str = "full"
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    @staticmethod
    def create(preset: str = "full", **kwargs) -> ScenarioConfig:
        """Validated configuration; unknown keys and bad values raise ConfigError naming them."""
        names = {f.name for f in fields(ScenarioConfig)} - {"extra", "preset"}
        for key in kwargs:
            if key not in names:
                raise ConfigError(
                    key, f"unknown configuration key (known: {', '.join(sorted(names))})"
                )
        if preset == "paper":
            base = ScenarioConfig(
                cav_sensors=(PAPER_CAMERA, PAPER_LIDAR),
                cis_sensors=(PAPER_CAMERA,),
                cav_localization=PAPER_LOCALIZATION,
                preset="paper",
            )
        elif preset == "full":
            base = ScenarioConfig()
        else:
            raise ConfigError("preset", f"unknown preset {preset!r} (known: 'full', 'paper')")
        config = replace(base, **kwargs)
        config.validate()
        return config

    def validate(self) -> None:
        """Raise ConfigError for the first bad field."""
        for name in ("n_cavs", "n_cis"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < 0:
                raise ConfigError(name, f"must be a non-negative integer, got {value!r}")
        if self.n_cavs + self.n_cis < 1:
            raise ConfigError("n_cavs", "a scenario needs at least one participant")
        if self.n_cavs > 16:
            raise ConfigError("n_cavs", "at most 16 CAVs fit the intersection")
        if len(self.cis_positions) < self.n_cis:
            raise ConfigError("cis_positions", f"{self.n_cis} CISs need as many positions")
        if self.frame_hz not in (1, 3, 5, 15):
            raise ConfigError("frame_hz", "must divide highway-env's 15 Hz: 1, 3, 5 or 15")
        for group in ("cav_sensors", "cis_sensors"):
            specs = getattr(self, group)
            if not specs:
                raise ConfigError(group, "each participant needs at least one sensor")
            for i, spec in enumerate(specs):
                where = f"{group}[{i}]"
                if spec.kind not in ("camera", "lidar"):
                    raise ConfigError(
                        f"{where}.kind", f"must be 'camera' or 'lidar', got {spec.kind!r}"
                    )
                if not (0.0 < spec.fov_deg <= 360.0):
                    raise ConfigError(
                        f"{where}.fov_deg", f"must be in (0, 360], got {spec.fov_deg}"
                    )
                if not (spec.range_m > 0 and math.isfinite(spec.range_m)):
                    raise ConfigError(f"{where}.range_m", f"must be positive, got {spec.range_m}")
                for p in ("b_d", "x_d", "b_r", "x_r"):
                    v = getattr(spec, p)
                    if not (v >= 0 and math.isfinite(v)):
                        raise ConfigError(f"{where}.{p}", f"must be finite and >= 0, got {v}")
                if spec.b_d <= 0 or spec.b_r <= 0:
                    raise ConfigError(f"{where}.b_d", "offsets b_d and b_r must be positive")
                if spec.rate_hz <= 0 or self.frame_hz % spec.rate_hz:
                    raise ConfigError(
                        f"{where}.rate_hz",
                        f"must divide frame_hz={self.frame_hz}, got {spec.rate_hz}",
                    )
        if self.round_s <= 0 or (self.round_s * self.frame_hz) % 1:
            raise ConfigError("round_s", "must be a positive whole number of frames")
        if not (0.0 <= self.min_visibility <= 1.0):
            raise ConfigError("min_visibility", "must be in [0, 1]")
        if not (0.0 < self.detection_probability <= 1.0):
            raise ConfigError("detection_probability", "must be in (0, 1]")
        if self.max_vehicles < self.n_cavs + 1:
            raise ConfigError("max_vehicles", "must exceed the number of CAVs")
        for name in ("n_rays", "live_frames", "observed_tracks"):
            if getattr(self, name) < 1:
                raise ConfigError(name, "must be at least 1")
        if self.accel_noise <= 0:
            raise ConfigError("accel_noise", "must be positive")
        if self.sensing not in ("imperfect", "ideal"):
            raise ConfigError("sensing", f"'imperfect' or 'ideal', got {self.sensing!r}")
        check_kernels(self.kernels)

    @property
    def frames_per_round(self) -> int:
        return int(round(self.round_s * self.frame_hz))

    @property
    def agent_names(self) -> tuple[str, ...]:
        return tuple(f"cav_{i}" for i in range(self.n_cavs)) + tuple(
            f"cis_{i}" for i in range(self.n_cis)
        )

    def participants(self) -> tuple[ParticipantInfo, ...]:
        """The public registry of participants the defense knows."""
        return tuple(
            ParticipantInfo(
                name,
                "cav" if name.startswith("cav") else "cis",
                self.cav_sensors if name.startswith("cav") else self.cis_sensors,
            )
            for name in self.agent_names
        )
