"""A simulation of the default scenario: what each participant sensed, and the fused error."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

import conclave_env
from conclave_env.sensing.covariance import mahalanobis2


@dataclass
class ParticipantSummary:
    name: str
    sensors: str
    detections_per_round: float
    tracks_per_round: float
    localization_error_m: float
    detection_nees: float  # mean squared Mahalanobis error of its detections (2 if calibrated)


@dataclass
class SimulationSummary:
    rounds: int
    participants: list[ParticipantSummary]
    fused_rmse_m: float
    ghosts_per_round: float
    missed_per_round: float
    vehicles_per_round: float


def simulate(
    rounds: int = 60,
    seed: int = 0,
    scene: str = "bank",
    defense: str = "none",
    progress: bool = True,
    **env_kwargs,
) -> SimulationSummary:
    """Run ``rounds`` rounds of the default scenario with honest participants."""
    env = conclave_env.parallel_env(
        defense=defense, scene=scene, max_rounds=rounds, **{"info_level": "full", **env_kwargs}
    )
    names = env.possible_agents
    env.reset(seed=seed)
    n_p = len(names)
    det = np.zeros(n_p)
    tracks = np.zeros(n_p)
    loc_err = np.zeros(n_p)
    nees_sum, nees_n = np.zeros(n_p), np.zeros(n_p)
    sq_err, matched, ghosts, missed, vehicles = 0.0, 0, 0, 0, 0
    zeros = {a: np.zeros(env.action_space(a).shape, np.float32) for a in names}
    for _ in tqdm(range(rounds), desc="simulating", unit="round", disable=not progress):
        _, _, _, infos = env.advance(zeros)  # no observation is read
        record = env.unwrapped.last_round
        sensing = record.sensing
        d = sensing.detections
        owner = d.sensor_owner
        per_sensor = d.detected.sum(axis=(0, 2))
        m2 = np.where(d.detected, mahalanobis2(d.true_error, d.covariance), 0.0).sum(axis=(0, 2))
        np.add.at(det, owner, per_sensor)
        np.add.at(nees_sum, owner, m2)
        np.add.at(nees_n, owner, per_sensor)
        for p, name in enumerate(names):
            tracks[p] += len(sensing.reports[name].tracks)
        loc_err += np.hypot(*(sensing.believed_pose[:, :2] - sensing.true_pose[:, :2]).T)
        vehicles += int(sensing.window.valid[-1].sum())
        pic = infos[names[0]]["picture"]
        if pic["rmse_m"] is not None:
            n = record.error.matched
            sq_err += pic["rmse_m"] ** 2 * n
            matched += n
        ghosts += pic["ghosts"]
        missed += pic["missed"]
    config = env.config
    env.close()
    parts = []
    for p, info in enumerate(config.participants()):
        parts.append(
            ParticipantSummary(
                info.name,
                "+".join(s.kind for s in info.sensors),
                det[p] / rounds,
                tracks[p] / rounds,
                loc_err[p] / rounds,
                nees_sum[p] / max(nees_n[p], 1),
            )
        )
    return SimulationSummary(
        rounds,
        parts,
        float(np.sqrt(sq_err / matched)) if matched else float("nan"),
        ghosts / rounds,
        missed / rounds,
        vehicles / rounds,
    )


def format_summary(summary: SimulationSummary) -> str:
    """The summary as a plain-text table."""
    lines = [
        f"{summary.rounds} rounds, {summary.vehicles_per_round:.1f} vehicles on the map per round",
        "",
        f"{'participant':<12}{'sensors':<14}{'detections/round':>17}{'tracks/round':>14}"
        f"{'loc. error m':>14}{'detection NEES':>16}",
    ]
    for p in summary.participants:
        lines.append(
            f"{p.name:<12}{p.sensors:<14}{p.detections_per_round:>17.1f}{p.tracks_per_round:>14.1f}"
            f"{p.localization_error_m:>14.2f}{p.detection_nees:>16.2f}"
        )
    lines += [
        "",
        f"fused picture: RMSE {summary.fused_rmse_m:.2f} m over matched tracks, "
        f"{summary.ghosts_per_round:.2f} ghost and {summary.missed_per_round:.2f} missed "
        "objects per round",
        "(detection NEES is 2.0 for a sensor whose reported covariance is calibrated)",
    ]
    return "\n".join(lines)
