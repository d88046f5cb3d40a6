"""The sense, localize and local-fusion stages of a round, vectorized over every sensor.

For each participant: a believed pose (true pose plus speed-dependent localization error); for
each sensor and frame: detections limited by FOV, range and modelled occlusion, with noise drawn
from the parameterized covariance; then local fusion into tracks in the global frame, whose
covariance adds the localization covariance. Fault hooks of these stages act here.
"""

from __future__ import annotations

import hashlib
import pickle
from dataclasses import dataclass

import numpy as np

from conclave_env import kernels as kernel_choice
from conclave_env.config import ScenarioConfig
from conclave_env.report import SensingReport, TrackSet
from conclave_env.scene.truth import TruthWindow
from conclave_env.sensing import imperfect as imp
from conclave_env.sensing.covariance import (
    axis_sigmas,
    inv2,
    oriented_covariance,
    oriented_covariance_cs,
    sample_oriented_cs,
)
from conclave_env.sensing.local_fusion import PRIOR_VELOCITY_VAR, BatchedCV, _model
from conclave_env.sensing.memo import SensingMemo
from conclave_env.sensing.visibility import _CULL_MARGIN, in_fov_and_range, visible_fraction
from conclave_env.stages import Fault, Stage

#: the stages this pipeline runs: the only faults it reads
SENSING_STAGES = (Stage.SENSE, Stage.LOCALIZE, Stage.LOCAL_FUSION)
SIZE_STD = 0.1  # m, box length/width noise
#: box of a clutter detection (length, width), metres: a car-sized false positive
CLUTTER_SIZE = (4.5, 1.8)
#: a CAV moving more than this between two frames has re-entered on another approach
REENTRY_JUMP_M = 15.0
HEADING_STD = np.radians(2.0)
_EYE2 = np.eye(2)
_CLUTTER_BOX = np.array(CLUTTER_SIZE, dtype=float)


@dataclass
class Detections:
    """Every sensor's detections of one round: arrays over (frame F, sensor S, object N)."""

    detected: np.ndarray  # (F, S, N) bool
    measured: np.ndarray  # (F, S, N, 2) global position, believed pose applied
    covariance: np.ndarray  # (F, S, N, 2, 2) the model's covariance (what the sensor reports)
    visibility: np.ndarray  # (P, N) visible fraction from each participant at round end
    sensor_owner: np.ndarray  # (S,) participant index of each sensor
    sensor_kind: tuple[str, ...]
    true_error: np.ndarray  # (F, S, N, 2) measurement minus truth before localization


@dataclass
class RoundSensing:
    """What the sensing stages produced this round."""

    reports: dict[str, SensingReport]
    detections: Detections
    true_pose: np.ndarray  # (P, 3)
    believed_pose: np.ndarray  # (P, 3)
    present: np.ndarray  # (P,) participant on the map this round
    window: TruthWindow


class SensingPipeline:
    """Turns a round of truth into every participant's sensing report."""

    def __init__(self, config: ScenarioConfig, center: tuple[float, float] = (0.0, 0.0)) -> None:
        """``center``: the scene's junction centre; CISs stand at ``cis_positions`` from it."""
        self.config = config
        #: "compiled" (conclave_env/kernels) or "reference" (the numpy code below)
        self.kernels = kernel_choice.resolve(getattr(config, "kernels", "auto"))
        self.names = config.agent_names
        self.n_cavs = config.n_cavs
        specs, owner, groups = [], [], []
        for p, info in enumerate(config.participants()):
            for spec in info.sensors:
                specs.append(spec)
                owner.append(p)
            groups.append(len(info.sensors))
        self.specs = tuple(specs)
        self.sensor_owner = np.array(owner)
        self.sensor_slots = np.full((len(groups), max(groups)), -1)
        for s_index, p in enumerate(owner):
            k = int((self.sensor_owner[:s_index] == p).sum())
            self.sensor_slots[p, k] = s_index
        self._frame_ok: dict[int, np.ndarray] = {}
        self._slot_mask = self.sensor_slots >= 0
        self._slot_index = np.where(self._slot_mask, self.sensor_slots, 0)
        self.sensor_kind = tuple(s.kind for s in specs)
        arr = lambda name: np.array([getattr(s, name) for s in specs], dtype=float)  # noqa: E731
        self.fov = np.radians(arr("fov_deg"))
        self.range = arr("range_m")
        self.mount = np.radians(arr("mount_yaw_deg"))
        self.b_d, self.x_d, self.b_r, self.x_r = arr("b_d"), arr("x_d"), arr("b_r"), arr("x_r")
        self.every = (config.frame_hz / arr("rate_hz")).astype(int)  # frames between samples
        n_p = len(self.names)
        self.is_cav = np.arange(n_p) < self.n_cavs
        loc = [config.cav_localization] * self.n_cavs + [config.cis_localization] * config.n_cis
        self.loc_params = np.array([[m.b_long, m.x_long, m.b_lat, m.x_lat] for m in loc])
        offset = np.array(config.cis_positions[: config.n_cis], dtype=float).reshape(-1, 2)
        cis_xy = np.asarray(center, dtype=float) + offset
        # each CIS looks at the centre
        self.cis_pose = np.column_stack([cis_xy, np.arctan2(-offset[:, 1], -offset[:, 0])])
        #: this episode's departures from the registered models (``sensing="imperfect"``),
        #: drawn from the episode's generator at the first round
        self.imperfections: imp.Imperfections | None = None
        #: each participant's longest sensor range (detector confidence falls with distance)
        self.max_range = np.array(
            [max(s.range_m for s in info.sensors) for info in config.participants()], dtype=float
        )

    def _frames_sampled(self, n_f: int) -> np.ndarray:
        """(F, S) the frames each sensor samples in a round of ``n_f`` frames (read-only)."""
        cache = self._frame_ok
        if n_f not in cache:
            ok = (np.arange(n_f)[:, None] % self.every[None, :]) == (n_f - 1) % self.every[None, :]
            ok.flags.writeable = False
            cache[n_f] = ok
        return cache[n_f]

    # ------------------------------------------------------------------ poses
    def true_poses(
        self, window: TruthWindow
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per frame, each participant's (x, y, heading), speed, presence and own box column."""
        n_f = len(window.times)
        n_p = len(self.names)
        pose = np.zeros((n_f, n_p, 3))
        speed = np.zeros((n_f, n_p))
        col = np.full((n_f, n_p), -1)
        cav_col = window.cav_index[:, : self.n_cavs]
        ok = cav_col >= 0
        safe = np.where(ok, cav_col, 0)
        fi = np.arange(n_f)[:, None]
        pose[:, : self.n_cavs, 0:2] = window.position[fi, safe]
        pose[:, : self.n_cavs, 2] = window.heading[fi, safe]
        speed[:, : self.n_cavs] = np.where(ok, window.speed[fi, safe], 0.0)
        col[:, : self.n_cavs] = np.where(ok, cav_col, -1)
        present = np.ones((n_f, n_p), dtype=bool)
        present[:, : self.n_cavs] = ok
        # a CAV that re-entered on another approach during the round senses from then on only
        if n_f > 1:
            step = np.diff(pose[:, : self.n_cavs, 0:2], axis=0)
            jump = np.sqrt(np.add.reduce(step * step, axis=-1))  # np.linalg.norm(step, axis=-1)
            jumped = jump > REENTRY_JUMP_M  # (F-1, C)
            after = np.cumsum(jumped[::-1], 0)[::-1] > 0  # a jump still to come
            present[:-1, : self.n_cavs] &= ~after
        pose[:, self.n_cavs :] = self.cis_pose
        return pose, speed, present, col

    def localization_sigmas(self, speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The localization model's (along-heading, cross-heading) sigmas at ``speed``, (P,)."""
        b_long, x_long, b_lat, x_lat = self.loc_params.T
        v = np.abs(speed)
        return b_long + x_long * v, b_lat + x_lat * v

    def localization_cov(self, heading: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """The localization model's position covariance for each participant, (P, 2, 2)."""
        return oriented_covariance(*self.localization_sigmas(speed), heading)

    # ------------------------------------------------------------------ the round
    def run(
        self,
        round_index: int,
        window: TruthWindow,
        rng: np.random.Generator,
        faults: tuple[Fault, ...] = (),
        intersection: tuple[np.ndarray, float] | None = None,
        memo: SensingMemo | None = None,
    ) -> RoundSensing:
        """Sense, localize and fuse locally; returns every participant's honest report.

        ``intersection`` (centre, radius) is the scene geometry local-fusion faults may use.
        With a ``memo`` (conclave_env/sensing/memo.py), a round whose every input another copy
        already sensed is read from it: the same result and the same random stream after it.
        """
        if memo is None:
            return self._run(round_index, window, rng, faults, intersection)
        # the faults these stages read: the started ones of these stages (report and transmit
        # faults act later, and what they drew from ``rng`` is in its state)
        time = float(window.times[-1])
        mine = tuple(f for f in faults if f.stage in SENSING_STAGES and f.start <= time)
        key = memo.key(self._fingerprint(intersection), round_index, window, rng, mine)
        if key is None:
            return self._run(round_index, window, rng, faults, intersection)
        hit = memo.get(key)
        if hit is not None:
            out, state, self.imperfections, after = hit
            rng.bit_generator.state = state
            if after is not None:  # a fault's state the round changed (E5's decisions)
                for f, done in zip(mine, pickle.loads(after), strict=True):
                    f.__dict__.update(done.__dict__)
            return out
        out = self._run(round_index, window, rng, faults, intersection)
        after = pickle.dumps(mine, protocol=5)
        memo.put(key, out, rng.bit_generator.state, self.imperfections, after)
        return out

    def _fingerprint(self, intersection) -> bytes:
        """A digest of everything but the round's inputs that sensing reads (configuration,
        sensor placement, drawn imperfections, the intersection); recomputed when the
        imperfections are drawn."""
        where = None
        if intersection is not None:
            where = (np.asarray(intersection[0], float).tobytes(), float(intersection[1]))
        cached = self.__dict__.get("_print")
        if cached is not None and cached[0] is self.imperfections and cached[1] == where:
            return cached[2]
        h = hashlib.blake2b(digest_size=20)
        h.update(pickle.dumps((self.config, self.imperfections, where), protocol=5))
        h.update(np.ascontiguousarray(self.cis_pose).data)
        self._print = (self.imperfections, where, h.digest())
        return self._print[2]

    def _run(
        self,
        round_index: int,
        window: TruthWindow,
        rng: np.random.Generator,
        faults: tuple[Fault, ...],
        intersection: tuple[np.ndarray, float] | None,
    ) -> RoundSensing:
        cfg = self.config
        time = float(window.times[-1])
        pose_f, speed_f, present_f, own_col_f = self.true_poses(window)
        last = window.last
        true_pose, speed = pose_f[last], speed_f[last]
        present = present_f[last]
        n_p, n_s, n_f, n_n = len(self.names), len(self.specs), len(window.times), len(window.ids)
        active = [f for f in faults if f.start <= time]
        real = getattr(cfg, "sensing", "ideal") == "imperfect"
        if real and self.imperfections is None:
            self.imperfections = imp.Imperfections.draw(rng, n_s, self.is_cav)
        imperf = self.imperfections if real else None

        # localize: one error draw per participant per round, along its heading
        sig_long, sig_lat = self.localization_sigmas(speed)
        cos_h, sin_h = np.cos(true_pose[:, 2]), np.sin(true_pose[:, 2])
        # localization_cov, from the cos/sin the error draw below uses too
        loc_cov = oriented_covariance_cs(sig_long, sig_lat, cos_h, sin_h)
        scale = np.ones(n_p)
        for f in active:
            if f.stage == Stage.LOCALIZE:
                for p, name in enumerate(self.names):
                    if name in f.target:
                        scale[p] *= f.localization_scale(name)
        if imperf is not None:
            scale = scale * imperf.localization_scale
        loc_err = sample_oriented_cs(rng, scale * sig_long, scale * sig_lat, cos_h, sin_h)
        believed = true_pose.copy()
        believed[:, 0:2] += loc_err

        # sense: sensor poses per frame (actual extrinsics include any yaw fault)
        yaw_fault = np.zeros(n_s)
        fusion_scale = np.ones(n_s)
        for f in active:
            for s, (p, kind) in enumerate(zip(self.sensor_owner, self.sensor_kind, strict=True)):
                name = self.names[p]
                if name not in f.target:
                    continue
                if f.stage == Stage.SENSE:
                    yaw_fault[s] += f.sensor_yaw_offset(name, kind)
                elif f.stage == Stage.LOCAL_FUSION:
                    fusion_scale[s] *= f.fusion_covariance_scale(name, kind)
        owner = self.sensor_owner
        yaw_true = yaw_fault if imperf is None else yaw_fault + imperf.yaw  # actual mount error
        s_xy = pose_f[:, owner, 0:2]  # (F, S, 2)
        s_heading = pose_f[:, owner, 2] + self.mount + yaw_true
        in_view, dist, bearing = in_fov_and_range(
            s_xy, s_heading, self.fov, self.range, window.position
        )
        # occlusion once per round, at the report time, from each participant's position
        kern = kernel_choice.kernels() if self.kernels == "compiled" else None
        if kern is not None:
            vis = kern.visible_fraction(
                np.ascontiguousarray(true_pose[:, 0:2], dtype=float),
                np.ascontiguousarray(window.position[last], dtype=float),
                np.ascontiguousarray(window.length[last], dtype=float),
                np.ascontiguousarray(window.width[last], dtype=float),
                np.ascontiguousarray(window.heading[last], dtype=float),
                np.ascontiguousarray(window.valid[last], dtype=bool),
                np.ascontiguousarray(own_col_f[last], dtype=np.int64),
                int(cfg.n_rays),
                _CULL_MARGIN,
            )
        else:
            vis = visible_fraction(
                true_pose[None, :, 0:2],
                window.position[last][None],
                window.length[last][None],
                window.width[last][None],
                window.heading[last][None],
                window.valid[last][None],
                own_col_f[last][None],
                cfg.n_rays,
            )[0]
        frame_ok = self._frames_sampled(n_f)
        own = own_col_f[:, owner][..., None] == np.arange(n_n)  # (F, S, N)
        detect = (
            in_view
            & window.valid[:, None, :]
            & ~own
            & (vis[owner][None] >= cfg.min_visibility)
            & present_f[:, owner][..., None]
            & frame_ok[..., None]
            & (rng.random((n_f, n_s, n_n)) < cfg.detection_probability)
        )
        if imperf is not None:
            detect &= ~imp.round_dropout(rng, n_s, n_n)[None]
        # measurement: the relative vector as the (possibly mis-mounted) sensor reports it
        seen_bearing = bearing - yaw_true[None, :, None]
        cos_b, sin_b = np.cos(seen_bearing), np.sin(seen_bearing)
        sig_a, sig_c = axis_sigmas(
            dist, self.b_d[:, None], self.x_d[:, None], self.b_r[:, None], self.x_r[:, None]
        )
        if imperf is None:
            noise = sample_oriented_cs(rng, sig_a, sig_c, cos_b, sin_b)
        else:  # actual noise: scaled, heavy-tailed (the reported covariance stays the model's)
            k = imperf.noise_scale[None, :, None] * imp.outlier_factor(rng, sig_a.shape)
            noise = sample_oriented_cs(rng, k * sig_a, k * sig_c, cos_b, sin_b)
        rel = np.empty(dist.shape + (2,))
        rel[..., 0] = cos_b * dist
        rel[..., 1] = sin_b * dist
        sensed = s_xy[:, :, None, :] + rel + noise  # in the participant's own (true-pose) frame
        if imperf is not None:
            h = window.heading
            velocity = window.speed[..., None] * np.stack([np.cos(h), np.sin(h)], -1)
            sensed = sensed + imp.jitter_offset(rng, velocity, n_s)
        true_error = sensed - window.position[:, None, :, :]
        cov = oriented_covariance_cs(sig_a, sig_c, cos_b, sin_b)
        measured = sensed + loc_err[owner][None, :, None, :]

        detections = Detections(detect, measured, cov, vis, owner, self.sensor_kind, true_error)
        present_ids = np.where(window.valid[last], window.ids, -1)  # -1: gone by the report
        fused_detect = self._dropped(
            detect, active, window.position[last], present_ids, intersection, rng
        )
        last_boxes = (
            window.position[last],
            np.stack([window.length[last], window.width[last]], -1),
            window.heading[last],
        )
        if imperf is not None:  # clutter: one extra object column per false detection
            sensed, cov, fused_detect, last_boxes = self._add_clutter(
                rng, s_xy, s_heading, frame_ok, yaw_true, sensed, cov, fused_detect, last_boxes
            )
        reports = self._local_fusion(
            round_index,
            time,
            last_boxes,
            sensed,
            cov * fusion_scale[None, :, None, None, None],
            fused_detect,
            believed,
            loc_err,
            loc_cov,
            speed,
            rng,
        )
        return RoundSensing(reports, detections, true_pose, believed, present, window)

    def _dropped(self, detect, active, positions, ids, intersection, rng) -> np.ndarray:
        """``detect`` less the detections local-fusion faults remove (E4, E5)."""
        out = detect
        for f in active:
            if f.stage != Stage.LOCAL_FUSION:
                continue
            for p, name in enumerate(self.names):
                if name not in f.target:
                    continue
                prob = np.broadcast_to(
                    f.detection_drop_probability(name, positions, intersection, ids, rng),
                    positions.shape[:1],
                )
                if not prob.any():
                    continue
                sens = np.flatnonzero(self.sensor_owner == p)
                keep = rng.random((detect.shape[0], sens.size, detect.shape[2])) >= prob
                out = out.copy() if out is detect else out
                out[:, sens] &= keep
        return out

    def _add_clutter(self, rng, s_xy, s_heading, frame_ok, yaw, sensed, cov, detect, boxes):
        """Append this round's clutter detections as objects seen by one sensor in one frame."""
        f, s, xy = imp.clutter(rng, s_xy, s_heading, self.fov, self.range, frame_ok)
        k = f.size
        if k == 0:
            return sensed, cov, detect, boxes
        n_f, n_s = detect.shape[:2]
        rel = xy - s_xy[f, s]
        dist = np.hypot(rel[:, 0], rel[:, 1])
        seen = np.arctan2(rel[:, 1], rel[:, 0]) - yaw[s]  # as the mis-mounted sensor reports it
        sig_a, sig_c = axis_sigmas(dist, self.b_d[s], self.x_d[s], self.b_r[s], self.x_r[s])
        col = np.arange(k)
        c_det = np.zeros((n_f, n_s, k), dtype=bool)
        c_det[f, s, col] = True
        c_sensed = np.zeros((n_f, n_s, k, 2))
        c_sensed[f, s, col] = s_xy[f, s] + dist[:, None] * np.column_stack(
            [np.cos(seen), np.sin(seen)]
        )
        c_cov = np.broadcast_to(_EYE2, (n_f, n_s, k, 2, 2)).copy()
        c_cov[f, s, col] = oriented_covariance(sig_a, sig_c, seen)
        pos, size, heading = boxes
        boxes = (
            np.concatenate([pos, c_sensed[f, s, col]]),
            np.concatenate([size, np.broadcast_to(_CLUTTER_BOX, (k, 2))]),
            np.concatenate([heading, rng.uniform(-np.pi, np.pi, k)]),
        )
        return (
            np.concatenate([sensed, c_sensed], axis=2),
            np.concatenate([cov, c_cov], axis=2),
            np.concatenate([detect, c_det], axis=2),
            boxes,
        )

    def _local_fusion(
        self, round_index, time, boxes, sensed, cov, detect, believed, loc_err, loc_cov, speed, rng
    ) -> dict[str, SensingReport]:
        cfg = self.config
        n_f, n_s, n_n = detect.shape
        n_p = len(self.names)
        has, idx = self._slot_mask, self._slot_index  # (P, K): each participant's k-th sensor
        m = detect[:, idx] & has[None, :, :, None]  # (F, P, K, N)
        seen_f = m.any(axis=2)  # (F, P, N)
        ever = seen_f.any(axis=0)  # (P, N)
        last_seen = np.where(ever, n_f - 1 - np.argmax(seen_f[::-1], axis=0), -1)
        live = last_seen >= n_f - cfg.live_frames
        # the filters of objects a participant detected this round (every other filter keeps
        # its prior, and is reported only if ``live_frames`` exceeds the round: then all run)
        run = np.flatnonzero(ever if not np.count_nonzero(live & ~ever) else np.ones_like(ever))
        p_r, n_r = np.divmod(run, n_n)
        seen_r = seen_f.reshape(n_f, -1)[:, run]  # (F, B)
        # a frame's detections of one object by several own sensors, fused in information form
        # first (for a linear filter this equals updating with each in turn), for every frame
        # at once; then one filter update per frame
        if idx.shape[1] == 1:
            z_r, r_r = sensed[:, idx[p_r, 0], n_r], cov[:, idx[p_r, 0], n_r]
        else:
            sensors, objects = idx[p_r], n_r[:, None]  # (B, K), (B, 1)
            m_r = detect[:, sensors, objects] & has[p_r][None]  # (F, B, K)
            info = inv2(cov[:, sensors, objects]) * m_r[..., None, None]  # (F, B, K, 2, 2)
            total = np.where(seen_r[..., None, None], info.sum(axis=2), _EYE2)
            r_r = inv2(total)
            s = sensed[:, sensors, objects]  # (F, B, K, 2); einsum has no fast path here
            y0 = (info[..., 0, 0] * s[..., 0] + info[..., 0, 1] * s[..., 1]).sum(axis=2)
            y1 = (info[..., 1, 0] * s[..., 0] + info[..., 1, 1] * s[..., 1]).sum(axis=2)
            z_r = np.empty(y0.shape + (2,))
            z_r[..., 0] = r_r[..., 0, 0] * y0 + r_r[..., 0, 1] * y1
            z_r[..., 1] = r_r[..., 1, 0] * y0 + r_r[..., 1, 1] * y1
        kern = kernel_choice.kernels() if self.kernels == "compiled" else None
        if kern is not None:  # the same filter loop, compiled
            dt = 1.0 / cfg.frame_hz
            kf_x, kf_P = kern.local_kf(
                np.ascontiguousarray(z_r, dtype=float),
                np.ascontiguousarray(r_r, dtype=float),
                np.ascontiguousarray(seen_r, dtype=bool),
                dt,
                np.ascontiguousarray(_model(dt, float(cfg.accel_noise))[1]),
                PRIOR_VELOCITY_VAR,
            )
        else:
            kf = BatchedCV(run.shape, 1.0 / cfg.frame_hz, cfg.accel_noise)
            for f in range(n_f):
                if f:
                    kf.predict()
                seen = seen_r[f]
                if np.count_nonzero(seen):
                    kf.update(z_r[f], r_r[f], seen)
            kf_x, kf_P = kf.x, kf.P
        position, size, heading = boxes
        size_noise = rng.normal(0.0, SIZE_STD, (n_p, n_n, 2))
        heading_noise = rng.normal(0.0, HEADING_STD, (n_p, n_n))
        confidence_noise = rng.normal(0, 0.03, (n_p, n_n))
        # every participant's live tracks at once (participant-major, as live[p] per p), then
        # one slice each; each value is computed as for the whole (P, N) grid
        p_l, n_l = np.nonzero(live)
        at = np.searchsorted(run, p_l * n_n + n_l)  # the live tracks' filters
        x_live = kf_x[at]
        tracked = x_live[:, 0:2] + loc_err[p_l]
        covariance = kf_P[at][:, 0:2, 0:2] + loc_cov[p_l]
        velocity = x_live[:, 2:4]
        rel = position[n_l] - believed[p_l, 0:2]
        dist = np.hypot(rel[:, 0], rel[:, 1])
        confidence = np.clip(
            0.95 - 0.4 * dist / self.max_range[p_l] + confidence_noise[p_l, n_l], 0.05, 1.0
        )
        size = np.abs(size[n_l] + size_noise[p_l, n_l])
        heading = heading[n_l] + heading_noise[p_l, n_l]
        position = tracked
        ends = np.cumsum(live.sum(axis=1)).tolist()
        poses, pose_covs, speeds = believed.copy(), loc_cov.copy(), speed.tolist()
        reports = {}
        start = 0
        for p, name in enumerate(self.names):
            end = ends[p]
            k = slice(start, end)
            start = end
            tracks = TrackSet(
                position[k], covariance[k], velocity[k], size[k], heading[k], confidence[k]
            )
            reports[name] = SensingReport(
                name, round_index, time, poses[p], pose_covs[p], speeds[p], tracks
            )
        return reports


__all__ = ["Detections", "RoundSensing", "SensingPipeline"]
