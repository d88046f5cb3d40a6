"""``defense="plain"``: gated fusion of every report, no authentication, no consensus, no trust.

Every track of every report, and every CAV's reported own position, is a measurement. Pairs
whose Mahalanobis distance under the summed covariances passes the chi-square 0.99 gate (2 dof)
are linked; connected components are objects, each fused by information-weighted averaging
(sum of inverse covariances). Vectorized over all pairs; scipy finds the components.
"""

from __future__ import annotations

import numpy as np

from conclave_env.defense.base import (
    Defense,
    FusedTracks,
    ParticipantInfo,
    ParticipantVerdict,
    RoundInput,
    Verdict,
    register_defense,
)
from conclave_env.report import SensingReport
from conclave_env.sensing.covariance import inv2

GATE_CHI2_99 = 9.21


def gather_measurements(
    reports: dict[str, SensingReport], participants: tuple[ParticipantInfo, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stack tracks and CAV own poses: positions (M, 2), covariances, velocities, sender index."""
    kinds = {p.name: p.kind for p in participants}
    order = {p.name: i for i, p in enumerate(participants)}
    pos, cov, vel, who = [], [], [], []
    for name, rep in reports.items():
        t = rep.tracks
        pos.append(t.position)
        cov.append(t.covariance)
        vel.append(t.velocity)
        who.append(np.full(len(t), order[name]))
        if kinds.get(name) == "cav":
            heading = rep.pose[2]
            pos.append(rep.pose[None, 0:2])
            cov.append(rep.pose_cov[None])
            vel.append(rep.speed * np.array([[np.cos(heading), np.sin(heading)]]))
            who.append(np.array([order[name]]))
    if not pos:
        return np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)), np.zeros(0, int)
    return np.concatenate(pos), np.concatenate(cov), np.concatenate(vel), np.concatenate(who)


def connected_components(adjacency: np.ndarray) -> tuple[int, np.ndarray]:
    """Components of a symmetric boolean adjacency by min-label propagation (dense, vectorized)."""
    n = len(adjacency)
    label = np.arange(n)
    while True:
        new = np.where(adjacency, label[None, :], n).min(axis=1)
        new = np.minimum(new, label)
        new = new[new]  # pointer jumping
        if np.array_equal(new, label):
            break
        label = new
    roots, compact = np.unique(label, return_inverse=True)
    return len(roots), compact


def fuse_by_gating(
    position: np.ndarray, covariance: np.ndarray, velocity: np.ndarray, gate: float = GATE_CHI2_99
) -> FusedTracks:
    """Link gated pairs, then information-weighted fusion of each connected component."""
    m = len(position)
    if m == 0:
        return FusedTracks.empty()
    diff = position[:, None, :] - position[None, :, :]
    s_inv = inv2(covariance[:, None] + covariance[None, :])
    d2 = np.einsum("ijk,ijkl,ijl->ij", diff, s_inv, diff)
    n_comp, label = connected_components(d2 <= gate)
    info = inv2(covariance)
    info_sum = np.zeros((n_comp, 2, 2))
    np.add.at(info_sum, label, info)
    weighted = np.zeros((n_comp, 2))
    np.add.at(weighted, label, np.einsum("mij,mj->mi", info, position))
    fused_cov = inv2(info_sum)
    fused_pos = np.einsum("cij,cj->ci", fused_cov, weighted)
    counts = np.bincount(label, minlength=n_comp)[:, None]
    fused_vel = np.zeros((n_comp, 2))
    np.add.at(fused_vel, label, velocity)
    return FusedTracks(fused_pos, fused_cov, fused_vel / counts)


@register_defense("plain")
class PlainFusion(Defense):
    """Gated information fusion of every report as it arrives; nobody is scored or flagged."""

    name = "plain"

    def __init__(self, config=None) -> None:
        """``config`` (the scenario's ScenarioConfig) is accepted and not needed."""

    def reset(self, participants: tuple[ParticipantInfo, ...], rng: np.random.Generator) -> None:
        self.participants = participants

    def judge(self, round_input: RoundInput) -> Verdict:
        pos, cov, vel, _ = gather_measurements(round_input.reports, self.participants)
        verdicts = {p.name: ParticipantVerdict(trust=0.0, flagged=False) for p in self.participants}
        return Verdict(verdicts, fuse_by_gating(pos, cov, vel), [], dict(round_input.reports))
