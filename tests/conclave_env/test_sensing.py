"""Sensing statistics, FOV/range/occlusion, and the local filter against filterpy."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from conclave_env.config import ScenarioConfig
from conclave_env.scene.truth import FrameTable, TruthWindow
from conclave_env.sensing.covariance import mahalanobis2, oriented_covariance, sample_oriented
from conclave_env.sensing.local_fusion import PRIOR_VELOCITY_VAR, BatchedCV
from conclave_env.sensing.pipeline import SensingPipeline
from conclave_env.sensing.visibility import in_fov_and_range, visible_fraction


def window_of(positions, headings=None, cav_cols=(0,), frames=5):
    """A static truth window: vehicles at ``positions``, CAV slot i on column cav_cols[i]."""
    return TruthWindow.from_table(table_of(positions, headings, cav_cols, frames))


def table_of(positions, headings=None, cav_cols=(0,), frames=5) -> FrameTable:
    """The frame table of ``window_of``, for tests that move vehicles between frames."""
    n = len(positions)
    pos = np.asarray(positions, float)
    headings = np.zeros(n) if headings is None else np.asarray(headings, float)
    table = FrameTable(
        np.arange(1, frames + 1) / 5.0,
        np.tile(np.arange(n), (frames, 1)),
        np.tile(pos, (frames, 1, 1)),
        np.tile(headings, (frames, 1)),
        np.zeros((frames, n)),
        np.full((frames, n), 5.0),
        np.full((frames, n), 2.0),
        np.tile(np.array(cav_cols), (frames, 1)),
    )
    return table


def one_cav_pipeline(**kw) -> SensingPipeline:
    kw.setdefault("sensing", "ideal")  # the registered model exactly (imperfect: its own tests)
    return SensingPipeline(
        ScenarioConfig.create(n_cavs=1, n_cis=0, detection_probability=1.0, **kw)
    )


def test_detection_mahalanobis_averages_two():
    """Honest detections' squared Mahalanobis error under the reported covariance averages 2."""
    rng = np.random.default_rng(0)
    pipe = one_cav_pipeline()
    # the CAV at the origin facing +x; targets spread out in front, none hiding another
    targets = [(0, 0)] + [(10 + 7 * i, (-1) ** i * (3 + 2 * i)) for i in range(6)]
    window = window_of(targets)
    values = []
    for r in range(300):
        d = pipe.run(r, window, rng).detections
        values.append(mahalanobis2(d.true_error[d.detected], d.covariance[d.detected]))
    m2 = np.concatenate(values)
    assert len(m2) > 5000
    assert abs(m2.mean() - 2.0) < 0.2
    # and the distribution is chi-square(2): P(m2 > 5.99) ~ 5 %
    assert abs(np.mean(m2 > 5.991) - 0.05) < 0.015


def test_sampler_matches_covariance():
    rng = np.random.default_rng(1)
    theta = np.full(200_000, 0.7)
    err = sample_oriented(rng, 2.0, 0.5, theta)
    cov = oriented_covariance(np.array(2.0), np.array(0.5), np.array(0.7))
    assert np.allclose(np.cov(err.T), cov, atol=0.03)


def test_occluded_object_not_detected():
    pipe = one_cav_pipeline()
    rng = np.random.default_rng(2)
    # vehicle 1 at 10 m hides vehicle 2 at 25 m on the same bearing; vehicle 3 is in the open
    window = window_of([(0, 0), (10, 0), (25, 0), (20, 12)])
    out = pipe.run(0, window, rng)
    vis = out.detections.visibility[0]
    assert vis[1] == 1.0 and vis[2] == 0.0 and vis[3] == 1.0
    seen = out.detections.detected.any(axis=(0, 1))
    assert seen[1] and not seen[2] and seen[3]
    assert not seen[0]  # never itself


def test_partial_occlusion_fraction():
    sensor = np.zeros((1, 2))
    centers = np.array([[10.0, 1.0], [30.0, 0.0]])
    frac = visible_fraction(
        sensor,
        centers,
        np.array([5.0, 5.0]),
        np.array([2.0, 2.0]),
        np.zeros(2),
        np.ones(2, bool),
        np.array([-1]),
        n_rays=64,
    )
    assert frac[0, 0] == 1.0
    assert 0.1 < frac[0, 1] < 0.9


def test_outside_fov_or_range_not_detected():
    pipe = one_cav_pipeline()
    rng = np.random.default_rng(3)
    # LIDAR range 60 m, 360 deg; camera 160 deg forward 50 m. Behind at 30 m: LIDAR only.
    window = window_of([(0, 0), (-30, 0), (80, 0), (15, 41), (5, 40)])
    det = pipe.run(0, window, rng).detections
    camera, lidar = det.sensor_kind.index("camera"), det.sensor_kind.index("lidar")
    seen_cam = det.detected[:, camera].any(0)
    seen_lidar = det.detected[:, lidar].any(0)
    assert not seen_cam[1] and seen_lidar[1]  # behind: outside the camera's FOV
    assert not seen_cam[2] and not seen_lidar[2]  # beyond both ranges
    assert seen_cam[3] and seen_lidar[3]  # 70 deg off-axis: inside the 160 deg camera FOV
    assert not seen_cam[4] and seen_lidar[4]  # 83 deg off-axis: outside it


def test_fov_helper_edges():
    mask, _, _ = in_fov_and_range(
        np.zeros((1, 2)),
        np.zeros(1),
        np.radians([90.0]),
        np.array([10.0]),
        np.array([[5.0, 4.9], [5.0, 5.1], [11.0, 0.0]]),
    )
    assert mask.tolist() == [[True, False, False]]


def test_batched_filter_matches_filterpy():
    rng = np.random.default_rng(4)
    dt, q = 0.2, 2.0
    batch = BatchedCV((3,), dt, q)
    refs: list[KalmanFilter | None] = [None] * 3
    for step in range(12):
        if step:
            batch.predict()
            for kf in refs:
                if kf is not None:
                    kf.predict()
        z = rng.normal(0, 5, (3, 2))
        a = rng.normal(size=(3, 2, 2))
        r = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(2)
        mask = rng.random(3) < 0.7
        batch.update(z, r, mask)
        for i in range(3):
            if not mask[i]:
                continue
            if refs[i] is None:  # first detection starts the track
                kf = KalmanFilter(dim_x=4, dim_z=2)
                kf.x = np.array([z[i, 0], z[i, 1], 0.0, 0.0])
                kf.P = np.zeros((4, 4))
                kf.P[:2, :2] = r[i]
                kf.P[2, 2] = kf.P[3, 3] = PRIOR_VELOCITY_VAR
                kf.F = batch.F.copy()
                kf.Q = batch.Q.copy()
                kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
                refs[i] = kf
            else:
                refs[i].update(z[i], R=r[i])
        for i, kf in enumerate(refs):
            if kf is None:
                continue
            assert np.allclose(batch.x[i], kf.x, atol=1e-9, rtol=0)
            assert np.allclose(batch.P[i], kf.P, atol=1e-9, rtol=1e-9), np.abs(
                batch.P[i] - kf.P
            ).max()


def test_report_covariance_includes_localization():
    pipe = one_cav_pipeline()
    rng = np.random.default_rng(5)
    window = window_of([(0, 0), (15, 3)])
    out = pipe.run(0, window, rng)
    rep = out.reports["cav_0"]
    assert len(rep.tracks) == 1
    local_only = rep.tracks.covariance[0] - rep.pose_cov
    assert np.all(np.linalg.eigvalsh(local_only) > 0)  # the local part is still a covariance
    assert np.all(np.linalg.eigvalsh(rep.pose_cov) > 0)


def test_reported_pose_covariance_is_the_localization_model():
    """Every report's pose covariance is ``localization_cov`` at its true heading and speed,
    bit for bit (the round computes it from shared cos/sin, not by its own formula)."""
    cfg = ScenarioConfig.create(n_cavs=2, n_cis=1, sensing="ideal")
    pipe = SensingPipeline(cfg)
    frames, pos = 5, np.array([[0.0, 0.0], [15.0, 3.0], [-10.0, 4.0]])
    table = FrameTable(
        np.arange(1, frames + 1) / 5.0,
        np.tile(np.arange(3), (frames, 1)),
        np.tile(pos, (frames, 1, 1)),
        np.tile([0.3, 2.0, -1.1], (frames, 1)),
        np.tile([6.0, 11.0, 3.0], (frames, 1)),  # speeds: the model's speed term acts
        np.full((frames, 3), 5.0),
        np.full((frames, 3), 2.0),
        np.tile(np.array([0, 1]), (frames, 1)),
    )
    window = TruthWindow.from_table(table)
    out = pipe.run(0, window, np.random.default_rng(4))
    speed = np.array([out.reports[n].speed for n in pipe.names])
    want = pipe.localization_cov(out.true_pose[:, 2], speed)
    got = np.stack([out.reports[n].pose_cov for n in pipe.names])
    assert got.tobytes() == want.tobytes()
    assert np.all(speed[:2] > 0)  # the speed term takes part


@pytest.mark.parametrize("kind", ["camera", "lidar"])
def test_yaw_fault_rotates_that_sensor_only(kind):
    from conclave_env.stages import Fault, Stage

    class Yaw(Fault):
        stage = Stage.SENSE

        def sensor_yaw_offset(self, agent, sensor_kind):
            return np.radians(self.severity) if sensor_kind == kind else 0.0

    pipe = one_cav_pipeline()
    window = window_of([(0, 0), (30, 0)])
    honest = pipe.run(0, window, np.random.default_rng(6)).detections
    faulty = pipe.run(
        0, window, np.random.default_rng(6), (Yaw("X", ("cav_0",), 10.0, 0.0),)
    ).detections
    s = honest.sensor_kind.index(kind)
    other = 1 - s
    shift = np.linalg.norm(faulty.measured[:, s, 1] - honest.measured[:, s, 1], axis=-1)
    assert np.all(shift[honest.detected[:, s, 1]] > 4.0)  # 30 m x 10 deg ~ 5.2 m
    assert np.array_equal(faulty.measured[:, other], honest.measured[:, other])


def test_plain_fusion_components_match_scipy():
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components as scipy_cc

    from conclave_env.defense.plain import connected_components

    rng = np.random.default_rng(9)
    for _ in range(50):
        n = int(rng.integers(1, 30))
        adj = rng.random((n, n)) < 0.08
        adj = adj | adj.T | np.eye(n, dtype=bool)
        k, label = connected_components(adj)
        k_ref, ref = scipy_cc(csr_matrix(adj), directed=False)
        assert k == k_ref
        # same partition: labels correspond one to one
        pairs = set(zip(label.tolist(), ref.tolist(), strict=True))
        assert len(pairs) == k


def test_reentering_cav_senses_only_after_the_jump():
    pipe = one_cav_pipeline()
    table = table_of([[0.0, 0.0], [20.0, 0.0], [-80.0, 3.0]])
    # the CAV (column 0) jumps from the origin to (-100, 0) between frames 2 and 3
    table.position[3:, 0] = [-100.0, 0.0]
    out = pipe.run(0, TruthWindow.from_table(table), np.random.default_rng(8))
    det = out.detections.detected
    assert not det[:3].any()  # nothing sensed from the old position
    assert det[3:, :, 2].any() and not det[3:, :, 1].any()  # from the new one: only what is near


def test_information_combined_update_equals_sequential_updates():
    rng = np.random.default_rng(10)
    seq, comb = BatchedCV((4,), 0.2, 2.0), BatchedCV((4,), 0.2, 2.0)
    for step in range(6):
        if step:
            seq.predict()
            comb.predict()
        z = rng.normal(0, 3, (2, 4, 2))
        a = rng.normal(size=(2, 4, 2, 2))
        r = a @ a.transpose(0, 1, 3, 2) + 0.2 * np.eye(2)
        m = rng.random((2, 4)) < 0.7
        for k in range(2):
            seq.update(z[k], r[k], m[k])
        from conclave_env.sensing.covariance import inv2

        info = inv2(r) * m[..., None, None]
        seen = m.any(0)
        total = np.where(seen[:, None, None], info.sum(0), np.eye(2))
        rc = inv2(total)
        zc = np.einsum("nij,nj->ni", rc, np.einsum("knij,knj->ni", info, z))
        comb.update(zc, rc, seen)
        assert np.allclose(seq.x, comb.x, atol=1e-9)
        assert np.allclose(seq.P, comb.P, atol=1e-9)


def test_track_is_reported_only_if_detected_in_the_last_live_frames():
    """docs/environment.md, "Local fusion": a track is reported if it was detected in the last
    ``live_frames`` (2) frames of the round; one that left the sensors' range before is not."""
    pipe = one_cav_pipeline()
    pos = np.array([[0.0, 0.0], [20.0, 0.0], [25.0, 5.0], [15.0, -6.0]])
    table = table_of(pos)
    table.position[3:, 1] = [500.0, 0.0]  # vehicle 1 out of range for the last 2 frames
    table.position[4:, 3] = [500.0, 0.0]  # vehicle 3 for the last frame only
    out = pipe.run(0, TruthWindow.from_table(table), np.random.default_rng(3))
    det = out.detections.detected.any(axis=1)  # (frames, vehicles): any of its sensors
    assert det[:3, 1].all() and not det[3:, 1].any()
    assert det[3, 3] and not det[4, 3] and det[:, 2].all()
    reported = out.reports["cav_0"].tracks.position
    assert len(reported) == 2  # vehicles 2 and 3
    near = np.linalg.norm(reported[:, None] - pos[None, [2, 3]], axis=-1).min(axis=0)
    assert (near < 3.0).all()


def test_partially_visible_vehicle_is_detected_only_above_min_visibility():
    """docs/environment.md, "Sensing model": detected when its visible fraction is at least
    ``min_visibility``; the same half-hidden vehicle is seen or not as the threshold moves."""
    window = window_of([(0, 0), (10, 1), (30, 0)])  # vehicle 1 hides part of vehicle 2
    seen, fraction = [], []
    for threshold in (0.1, 0.9):
        out = one_cav_pipeline(min_visibility=threshold).run(0, window, np.random.default_rng(1))
        fraction.append(out.detections.visibility[0, 2])
        seen.append(bool(out.detections.detected[:, :, 2].any()))
    assert 0.1 < fraction[0] == fraction[1] < 0.9  # partly hidden, whatever the threshold
    assert seen == [True, False]


def test_visible_vehicles_are_detected_with_detection_probability():
    """Each (frame, sensor) detection of a visible vehicle succeeds with probability
    ``detection_probability``."""
    cfg = ScenarioConfig.create(n_cavs=1, n_cis=0, detection_probability=0.6, sensing="ideal")
    pipe = SensingPipeline(cfg)
    window = window_of([(0, 0), (12, 3), (-9, 6), (20, -4)])  # all in the LIDAR's open view
    rng = np.random.default_rng(4)
    hits = []
    for r in range(40):
        det = pipe.run(r, window, rng).detections.detected  # (frames, sensors, vehicles)
        hits.append(det[:, 1, 1:])  # the LIDAR (360 deg), the three other vehicles
    rate = np.mean(hits)  # 40 rounds x 5 frames x 3 vehicles = 600 draws
    assert abs(rate - 0.6) < 0.07  # 3.5 sigma
