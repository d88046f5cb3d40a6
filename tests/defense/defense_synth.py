"""Synthetic multi-participant sensing for the trust-stage tests and benchmark.

Vehicles drive six parallel lanes through the origin (no crossings, so no overlapping boxes);
the first ``n_cavs`` of
them are CAVs, CISs stand at the configured corners. Each participant's sensors detect what is
in FOV and range and at least half visible (``conclave_env.sensing.visibility``), with noise
drawn from the parameterized covariance (``conclave_env.sensing.covariance``) and the config's
sensor constants; the local fusion is the information-weighted mean of its sensors' detections,
and its reported covariance is exactly the covariance of that estimate plus the localization
covariance (a calibrated reporter). Fault hooks of the sense, localize, local-fusion and report
stages act as in the real pipeline.
"""

from __future__ import annotations

import numpy as np

from conclave_env.config import ScenarioConfig
from conclave_env.defense.observability import SensorLayout
from conclave_env.report import SensingReport, TrackSet
from conclave_env.sensing.covariance import inv2, oriented_covariance, sample_oriented
from conclave_env.sensing.visibility import visible_fraction
from conclave_env.stages import Fault, ReportContext, Stage

LANE_OFFSETS = np.array([-8.75, -5.25, -1.75, 1.75, 5.25, 8.75])


class SyntheticScene:
    """Ground truth plus calibrated reports of every participant, round by round."""

    def __init__(
        self,
        rng: np.random.Generator,
        n_vehicles: int = 12,
        n_cavs: int = 4,
        n_cis: int = 2,
        extent: float = 45.0,
        p_detect: float = 0.97,
        config: ScenarioConfig | None = None,
    ) -> None:
        self.rng = rng
        self.extent = extent
        self.p_detect = p_detect
        cis_positions = ((14.0, 14.0), (-14.0, -14.0), (14.0, -14.0), (-14.0, 14.0)) * 8
        self.config = config or ScenarioConfig.create(
            n_cavs=n_cavs,
            n_cis=n_cis,
            max_vehicles=max(n_vehicles, n_cavs + 1),
            cis_positions=cis_positions[: max(n_cis, 2)],
        )
        self.participants = self.config.participants()
        self.layout = SensorLayout.of(self.participants)
        self.n_cavs, self.n_cis = n_cavs, n_cis
        n = n_vehicles
        # parallel lanes along x (no crossings, no overlaps): south half eastbound, north westbound
        lane = np.arange(n) % len(LANE_OFFSETS)
        self.offset = LANE_OFFSETS[lane]
        self.direction = np.where(self.offset < 0, 0.0, np.pi)
        slot = np.arange(n) // len(LANE_OFFSETS)
        per_lane = int(np.ceil(n / len(LANE_OFFSETS)))
        gap = 2 * extent / max(per_lane, 1)
        self.s = -extent + gap * slot + rng.uniform(0, max(gap - 8.0, 0.0), len(LANE_OFFSETS))[lane]
        self.speed = rng.uniform(4.0, 12.0, len(LANE_OFFSETS))[lane]
        self.size = np.column_stack([rng.uniform(4.0, 5.0, n), rng.uniform(1.7, 2.0, n)])
        cis = np.array(self.config.cis_positions[:n_cis], dtype=float).reshape(-1, 2)
        self.cis_pose = np.column_stack([cis, np.arctan2(-cis[:, 1], -cis[:, 0])])
        loc = [self.config.cav_localization] * n_cavs + [self.config.cis_localization] * n_cis
        self.loc = np.array([[m.b_long, m.x_long, m.b_lat, m.x_lat] for m in loc])
        self.time = 0.0

    # --- truth ---------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        sign = np.cos(self.direction)
        return np.column_stack([sign * self.s, self.offset])

    @property
    def velocity(self) -> np.ndarray:
        d = self.direction
        return self.speed[:, None] * np.column_stack([np.cos(d), np.sin(d)])

    def step(self, dt: float = 1.0) -> None:
        """Advance the traffic; a vehicle leaving the area re-enters on the other side."""
        self.s = self.s + self.speed * dt
        self.s = np.where(self.s > self.extent, self.s - 2 * self.extent, self.s)
        self.time += dt

    def true_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(pose (P, 3), speed (P,)) of every participant."""
        cav = np.column_stack([self.position[: self.n_cavs], self.direction[: self.n_cavs]])
        pose = np.concatenate([cav, self.cis_pose])
        speed = np.concatenate([self.speed[: self.n_cavs], np.zeros(self.n_cis)])
        return pose, speed

    # --- reports -------------------------------------------------------------------------
    def reports(self, round_index: int, faults: tuple[Fault, ...] = ()) -> dict[str, SensingReport]:
        """Every participant's report of the current truth."""
        rng, lay = self.rng, self.layout
        names = [p.name for p in self.participants]
        n_p, n_v, n_s = len(names), len(self.s), lay.owner.size
        pose, speed = self.true_poses()
        active = [f for f in faults if f.start <= self.time]
        loc_scale = np.ones(n_p)
        yaw = np.zeros(n_s)
        fscale = np.ones(n_s)
        kinds = [s.kind for p in self.participants for s in p.sensors]
        for f in active:
            for p, name in enumerate(names):
                if name in f.target and f.stage == Stage.LOCALIZE:
                    loc_scale[p] *= f.localization_scale(name)
            for s, kind in enumerate(kinds):
                name = names[lay.owner[s]]
                if name not in f.target:
                    continue
                if f.stage == Stage.SENSE:
                    yaw[s] += f.sensor_yaw_offset(name, kind)
                elif f.stage == Stage.LOCAL_FUSION:
                    fscale[s] *= f.fusion_covariance_scale(name, kind)
        b_long, x_long, b_lat, x_lat = self.loc.T
        sl, sc = b_long + x_long * speed, b_lat + x_lat * speed
        loc_cov = oriented_covariance(sl, sc, pose[:, 2])
        loc_err = sample_oriented(rng, loc_scale * sl, loc_scale * sc, pose[:, 2])
        truth = self.position
        own = np.full(n_p, -1)
        own[: self.n_cavs] = np.arange(self.n_cavs)
        vis = visible_fraction(
            pose[:, 0:2],
            truth,
            self.size[:, 0],
            self.size[:, 1],
            self.direction,
            np.ones(n_v, bool),
            own,
            self.config.n_rays,
        )
        sp = pose[lay.owner]
        rel = truth[None] - sp[:, None, 0:2]  # (S, V, 2)
        dist = np.hypot(rel[..., 0], rel[..., 1])
        bearing = np.arctan2(rel[..., 1], rel[..., 0])
        axis = (sp[:, 2] + lay.mount + yaw)[:, None]
        off = np.abs((bearing - axis + np.pi) % (2 * np.pi) - np.pi)
        det = (
            (off <= lay.fov[:, None] / 2)
            & (dist <= lay.range_m[:, None])
            & (vis[lay.owner] >= self.config.min_visibility)
            & (own[lay.owner][:, None] != np.arange(n_v))
            & (rng.random((n_s, n_v)) < self.p_detect)
        )
        for f in active:  # local-fusion removals (E4, E5): detections dropped before fusion
            if f.stage != Stage.LOCAL_FUSION:
                continue
            for p, name in enumerate(names):
                prob = np.broadcast_to(
                    f.detection_drop_probability(name, truth, (np.zeros(2), 15.0)), (n_v,)
                )
                if name in f.target and prob.any():
                    s_p = lay.owner == p
                    det[s_p] &= rng.random((int(s_p.sum()), n_v)) >= prob
        seen = bearing - yaw[:, None]
        sa = lay.b_d[:, None] + lay.x_d[:, None] * dist
        sc2 = lay.b_r[:, None] + lay.x_r[:, None] * dist
        noise = sample_oriented(rng, sa, sc2, seen)
        unit = np.stack([np.cos(seen), np.sin(seen)], -1)
        z_s = sp[:, None, 0:2] + dist[..., None] * unit + noise
        cov_true = oriented_covariance(sa, sc2, seen)
        info = inv2(cov_true * fscale[:, None, None, None]) * det[..., None, None]
        # local fusion per participant: information-weighted mean of its sensors
        I_p = np.zeros((n_p, n_v, 2, 2))
        np.add.at(I_p, lay.owner, info)
        i_p = np.zeros((n_p, n_v, 2))
        np.add.at(i_p, lay.owner, np.einsum("svij,svj->svi", info, z_s))
        seen_p = np.zeros((n_p, n_v), bool)
        np.logical_or.at(seen_p, lay.owner, det)
        I_safe = np.where(seen_p[..., None, None], I_p, np.eye(2))
        C = inv2(I_safe)
        z_p = np.einsum("pvij,pvj->pvi", C, i_p) + loc_err[:, None, :]
        rng_max = np.zeros(n_p)
        np.maximum.at(rng_max, lay.owner, lay.range_m)
        d_p = np.hypot(*(truth[None] - pose[:, None, 0:2]).transpose(2, 0, 1))
        out = {}
        for p, name in enumerate(names):
            k = seen_p[p]
            nk = int(k.sum())
            tracks = TrackSet(
                z_p[p, k],
                C[p, k] + loc_cov[p],
                self.velocity[k] + rng.normal(0, 0.3, (nk, 2)),
                np.abs(self.size[k] + rng.normal(0, 0.1, (nk, 2))),
                self.direction[k] + rng.normal(0, np.radians(2), nk),
                np.clip(0.95 - 0.4 * d_p[p, k] / rng_max[p] + rng.normal(0, 0.03, nk), 0.05, 1),
            )
            believed = pose[p].copy()
            believed[0:2] += loc_err[p]
            rep = SensingReport(
                name, round_index, self.time, believed, loc_cov[p].copy(), float(speed[p]), tracks
            )
            ctx = ReportContext(np.zeros(2), 15.0, pose[p].copy())
            for f in active:
                if f.stage == Stage.REPORT and name in f.target:
                    rep = f.tamper_report(rep, rng, ctx)
            out[name] = rep
        return out


def run(stage, scene: SyntheticScene, rounds: int, faults=(), rng=None, start_round: int = 0):
    """Run ``rounds`` rounds of ``stage`` on ``scene``; returns the list of outcomes."""
    outcomes = []
    for k in range(start_round, start_round + rounds):
        reports = scene.reports(k, faults)
        outcomes.append(stage.score(k, scene.time, reports))
        scene.step(1.0)
    return outcomes


# --- controlled static scenes for unit tests -------------------------------------------------


def omni_sensor(range_m: float = 100.0):
    """A 360-degree LIDAR-like SensorSpec with the full-scale LIDAR error model."""
    from conclave_env.config import LIDAR
    from conclave_env.defense.base import SensorSpec

    return SensorSpec(
        "lidar", 360.0, range_m, 0.0, LIDAR.rate_hz, LIDAR.b_d, LIDAR.x_d, LIDAR.b_r, LIDAR.x_r
    )


def ring_participants(n: int, radius: float = 30.0, kind: str = "cis", range_m: float = 100.0):
    """``n`` participants on a circle around the origin, each with one omni sensor."""
    from conclave_env.defense.base import ParticipantInfo

    ang = 2 * np.pi * np.arange(n) / n
    poses = np.column_stack([radius * np.cos(ang), radius * np.sin(ang), ang + np.pi])
    infos = tuple(ParticipantInfo(f"{kind}_{i}", kind, (omni_sensor(range_m),)) for i in range(n))
    return infos, poses


def static_reports(
    rng: np.random.Generator,
    infos,
    poses: np.ndarray,
    truth: np.ndarray,
    round_index: int = 0,
    time: float | None = None,
    detect: np.ndarray | None = None,
    offset: dict | None = None,
    cov_scale: dict | None = None,
    confidence: dict | None = None,
    extra: dict | None = None,
) -> dict[str, SensingReport]:
    """Calibrated single-frame reports of static objects ``truth`` (N, 2) by ``infos``.

    ``detect`` (P, N) chooses who reports what (default: all); ``offset`` maps a participant to
    a (2,) or (N, 2) shift added to its reported positions; ``cov_scale`` to a factor on the
    covariance it reports (the noise stays the model's); ``confidence`` to its detector
    confidence (default 0.9); ``extra`` to (K, 2) positions of ghost tracks it adds. Poses are
    reported exactly with a small covariance.
    """
    from conclave_env.config import CIS_LOCALIZATION

    n_p, n = len(infos), truth.shape[0]
    detect = np.ones((n_p, n), bool) if detect is None else detect
    out = {}
    for p, info in enumerate(infos):
        s = info.sensors[0]
        rel = truth - poses[p, 0:2]
        d = np.hypot(rel[:, 0], rel[:, 1])
        th = np.arctan2(rel[:, 1], rel[:, 0])
        sa, sc = s.b_d + s.x_d * d, s.b_r + s.x_r * d
        loc = CIS_LOCALIZATION.b_long
        R = oriented_covariance(sa, sc, th) + loc**2 * np.eye(2)
        z = truth + sample_oriented(rng, sa, sc, th) + rng.normal(0, loc, (n, 2))
        if offset and info.name in offset:
            z = z + offset[info.name]
        if cov_scale and info.name in cov_scale:
            R = R * cov_scale[info.name]
        k = detect[p]
        z, R = z[k], R[k]
        if extra and info.name in extra:
            g = np.asarray(extra[info.name], float).reshape(-1, 2)
            z = np.concatenate([z, g])
            typical = R.mean(0) if len(R) else 0.1 * np.eye(2)
            R = np.concatenate([R, np.tile(typical, (len(g), 1, 1))])
        nk = len(z)
        conf = (confidence or {}).get(info.name, 0.9)
        tracks = TrackSet(
            z,
            R,
            np.zeros((nk, 2)),
            np.tile([4.5, 1.8], (nk, 1)),
            np.zeros(nk),
            np.full(nk, conf, dtype=float),
        )
        out[info.name] = SensingReport(
            info.name,
            round_index,
            float(round_index if time is None else time),
            poses[p].copy(),
            loc**2 * np.eye(2),
            0.0,
            tracks,
        )
    return out
