"""Global fusion: information combination = sequential UKF, track life cycle, CAV poses."""

from __future__ import annotations

import numpy as np
import pytest
from defense_synth import ring_participants, static_reports
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from conclave_env.defense.base import ParticipantInfo
from conclave_env.defense.fusion import Association, GlobalFusion
from conclave_env.defense.measurements import build_measurements
from conclave_env.defense.trust_base import NoTrust

OBJECTS = np.array([[-10.0, 0.0], [8.0, 9.0], [6.0, -12.0]])


def test_combined_update_equals_sequential_filterpy_ukf() -> None:
    rng = np.random.default_rng(0)
    infos, poses = ring_participants(3)
    reports = static_reports(rng, infos, poses, OBJECTS[:1])
    meas = build_measurements(reports, infos)
    fu = GlobalFusion(n_participants=3)
    x0 = np.array([[-9.5, 0.3, 1.0, -0.5]])
    P0 = np.diag([2.0, 1.5, 1.0, 1.0])[None] + 0.2
    fu._append(x0, P0, np.array([[4.5, 1.8]]), np.zeros(1))
    assoc = Association(
        np.zeros(3, int), np.arange(3), np.ones(3), np.zeros(3, int), np.ones(3, bool)
    )
    x, P = fu.update(meas, assoc, np.ones(3), np.ones(3, bool))
    sp = MerweScaledSigmaPoints(4, alpha=1.0, beta=2.0, kappa=0.0)
    f = UnscentedKalmanFilter(4, 2, 1.0, hx=lambda s: s[:2], fx=lambda s, dt: s, points=sp)
    f.x, f.P = x0[0].copy(), P0[0].copy()
    for m in range(3):
        f.sigmas_f = sp.sigma_points(f.x, f.P)
        f.update(meas.z[m], R=meas.R[m])
    np.testing.assert_allclose(x[0], f.x, atol=1e-9)
    np.testing.assert_allclose(P[0], f.P, atol=1e-9)


def test_track_birth_confirmation_and_deletion() -> None:
    rng = np.random.default_rng(1)
    infos, poses = ring_participants(4)
    stage = NoTrust()
    stage.reset(infos, rng)
    out0 = stage.score(0, 0.0, static_reports(rng, infos, poses, OBJECTS, 0))
    assert len(stage.fusion) == 3 and not stage.fusion.confirmed.any()
    assert len(out0.fused) == 3  # voted existing in their first round
    stage.score(1, 1.0, static_reports(rng, infos, poses, OBJECTS, 1))
    assert stage.fusion.confirmed.all()
    gone = np.ones((4, 3), bool)
    gone[:, 2] = False  # object 2 leaves
    out = stage.score(2, 2.0, static_reports(rng, infos, poses, OBJECTS, 2, detect=gone))
    assert len(stage.fusion) == 3 and len(out.fused) == 2  # coasting, not output
    stage.score(3, 3.0, static_reports(rng, infos, poses, OBJECTS, 3, detect=gone))
    assert len(stage.fusion) == 2  # deleted after two misses


def test_fused_position_beats_single_reporters() -> None:
    rng = np.random.default_rng(2)
    infos, poses = ring_participants(6)
    stage = NoTrust()
    stage.reset(infos, rng)
    err_fused, err_single = [], []
    for k in range(20):
        reports = static_reports(rng, infos, poses, OBJECTS, k)
        out = stage.score(k, float(k), reports)
        d = np.linalg.norm(out.fused.position[:, None] - OBJECTS[None], axis=-1).min(1)
        err_fused.append(d)
        err_single.append(np.linalg.norm(reports["cis_0"].tracks.position - OBJECTS, axis=1))
    rmse = np.sqrt(np.mean(np.square(err_fused[5:])))
    assert rmse < 0.6 * np.sqrt(np.mean(np.square(err_single)))
    assert out.contributors.shape == (3, 6) and out.contributors.all()


def test_cav_own_pose_is_fused_with_the_others_view_of_it() -> None:
    rng = np.random.default_rng(3)
    infos, poses = ring_participants(4)
    cav_pose = np.array([0.0, 0.0, 0.5])
    cav = ParticipantInfo("cav_0", "cav", infos[0].sensors)
    infos = (cav,) + infos
    poses = np.vstack([cav_pose, poses])
    seen = np.ones((5, 1), bool)
    seen[0] = False  # a CAV does not report itself as a track
    stage = NoTrust()
    stage.reset(infos, rng)
    for k in range(3):
        out = stage.score(
            k, float(k), static_reports(rng, infos, poses, cav_pose[None, 0:2], k, detect=seen)
        )
    assert len(out.fused) == 1
    assert out.contributors[0].all()  # the CAV's pose and the four views of it


def test_measurements_of_one_reports_object_are_built_once_and_read_only() -> None:
    """Two trust stages reading the same agreed reports (the defense's, the campaign's no-trust
    shadow) share one flattening, which nobody may write into; other reports, an unequal
    registry or a fresh dict of the same reports get their own, equal to a fresh build."""
    from conclave_env.defense.measurements import _build

    rng = np.random.default_rng(1)
    infos, poses = ring_participants(3)
    reports = static_reports(rng, infos, poses, OBJECTS)
    first = build_measurements(reports, infos)
    twin_registry = tuple(ParticipantInfo(p.name, p.kind, p.sensors) for p in infos)
    assert twin_registry == infos and twin_registry is not infos
    assert build_measurements(reports, twin_registry) is first
    assert not first.z.flags.writeable and not first.present.flags.writeable
    again = build_measurements(dict(reports), infos)
    assert again is not first
    fresh = _build(reports, infos)
    for name, value in vars(fresh).items():
        assert np.array_equal(getattr(first, name), value), name
        assert np.array_equal(getattr(again, name), value), name
    other = static_reports(rng, infos, poses, OBJECTS)
    assert not np.array_equal(build_measurements(other, infos).z, first.z)
    fewer = tuple(infos[:2]) + (ParticipantInfo("cis_9", infos[2].kind, infos[2].sensors),)
    with pytest.raises(ValueError):  # a registry that differs is not served the cached result
        build_measurements(other, fewer)


def test_a_reports_dict_changed_after_it_was_read_is_flattened_again():
    """The one-entry cache compares the report objects, not only the dict's identity."""
    from conclave_env.defense.measurements import _build

    rng = np.random.default_rng(2)
    infos, poses = ring_participants(3)
    reports = static_reports(rng, infos, poses, OBJECTS)
    first = build_measurements(reports, infos)
    name = next(iter(reports))
    reports[name] = static_reports(rng, infos, poses, OBJECTS)[name]  # the same dict, changed
    again = build_measurements(reports, infos)
    assert again is not first
    assert np.array_equal(again.z, _build(reports, infos).z)
    assert not np.array_equal(again.z, first.z)
