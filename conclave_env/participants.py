"""The public registry: participants and their sensors' characterization."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SensorSpec:
    """A sensor's public characterization, known to every participant and to the defense."""

    kind: str  # "camera" | "lidar"
    fov_deg: float
    range_m: float
    mount_yaw_deg: float  # relative to the platform heading
    rate_hz: float
    # parameterized covariance: sigma_along = b_d + x_d d, sigma_cross = b_r + x_r d (metres)
    b_d: float
    x_d: float
    b_r: float
    x_r: float


@dataclass(frozen=True)
class ParticipantInfo:
    """A participant as the defense knows it: its name, kind and registered sensors."""

    name: str
    kind: str  # "cav" | "cis"
    sensors: tuple[SensorSpec, ...]
