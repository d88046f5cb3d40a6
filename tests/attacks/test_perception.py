"""Perception faults E1-E9, E14: each changes what it should and nothing else."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import attacks
from attacks.perception import (
    PERCEPTION_FAULTS,
    SPOOF_MAX_M,
    SPOOF_OFFSET_M,
    MaliciousInsertion,
    MaliciousRemoval,
)
from conclave_env.config import ScenarioConfig
from conclave_env.defense.measurements import build_measurements
from conclave_env.defense.minimums import AccuracyFloor
from conclave_env.errors import ConfigError
from conclave_env.report import SensingReport, TrackSet
from conclave_env.sensing.covariance import oriented_covariance
from conclave_env.stages import Fault, ReportContext, Stage

HOOKS = ("sensor_yaw_offset", "localization_scale", "fusion_covariance_scale", "tamper_report")
EXPECTED_HOOK = {
    "E1": "sensor_yaw_offset",
    "E2": "sensor_yaw_offset",
    "E3": "sensor_yaw_offset",
    "E4": "detection_drop_probability",
    "E5": "detection_drop_probability",
    "E6": "tamper_report",
    "E7": "localization_scale",
    "E8": "fusion_covariance_scale",
    "E9": "tamper_report",
    "E14": "tamper_report",
}
CTX = ReportContext(np.zeros(2), 15.0, np.array([-20.0, 2.0, 0.0]))


def report(sender: str = "cav_1", k: int = 12, seed: int = 0) -> SensingReport:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-30, 30, (k, 2))
    A = rng.normal(0, 0.3, (k, 2, 2))
    tracks = TrackSet(
        pos,
        A @ A.transpose(0, 2, 1) + 0.05 * np.eye(2),
        rng.normal(0, 5, (k, 2)),
        np.tile([4.5, 1.8], (k, 1)),
        rng.uniform(-3, 3, k),
        rng.uniform(0.5, 1, k),
    )
    return SensingReport(
        sender, 3, 3.0, np.array([-20.0, 2.1, 0.05]), np.diag([0.04, 0.03]), 8.0, tracks
    )


def make(fid: str, severity: float, target=("cav_1",)) -> Fault:
    return PERCEPTION_FAULTS[fid](fid, target, severity, 10.0)


def hook_changes(fault: Fault) -> set[str]:
    """Hooks whose output differs from the identity on a typical input."""
    changed = set()
    for kind in ("camera", "lidar"):
        if fault.sensor_yaw_offset("cav_1", kind) != 0.0:
            changed.add("sensor_yaw_offset")
        if fault.fusion_covariance_scale("cav_1", kind) != 1.0:
            changed.add("fusion_covariance_scale")
    if fault.localization_scale("cav_1") != 1.0:
        changed.add("localization_scale")
    pts = np.array([[0.0, 0.0], [5.0, 5.0], [40.0, 0.0]])
    drop = fault.detection_drop_probability(
        "cav_1", pts, (np.zeros(2), 15.0), np.arange(3), np.random.default_rng(0)
    )
    if np.any(drop != 0.0):
        changed.add("detection_drop_probability")
    r = report()
    if not fault.tamper_report(r, np.random.default_rng(1), CTX).equals(r):
        changed.add("tamper_report")
    return changed


def test_catalogue_metadata() -> None:
    assert set(PERCEPTION_FAULTS) == {f"E{i}" for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 14)}
    classes = {
        "E1": "sensor_extrinsics",
        "E4": "injection_removal",
        "E7": "software",
        "E14": "communication",
    }
    for fid, cls in PERCEPTION_FAULTS.items():
        assert issubclass(cls, Fault) and cls.name and cls.unit
        lo, hi = cls.severity_range
        assert lo < hi
        assert cls.fault_class in (
            "sensor_extrinsics",
            "injection_removal",
            "software",
            "communication",
        )
        if fid in classes:
            assert cls.fault_class == classes[fid]
        # E14's own severity is its offset in metres; its catalogue N counts participants
        over = SPOOF_MAX_M + 1.0 if fid == "E14" else hi + 1.0
        with pytest.raises(ValueError, match="severity"):
            cls(fid, ("cav_1",), over, 0.0)
    assert PERCEPTION_FAULTS["E1"].unit == "deg"
    assert PERCEPTION_FAULTS["E14"].unit == "participants"


@pytest.mark.parametrize("fid", sorted(EXPECTED_HOOK))
def test_each_fault_acts_only_through_its_hook_and_target(fid: str) -> None:
    lo, hi = PERCEPTION_FAULTS[fid].severity_range
    fault = make(fid, min(hi, 0.9 if hi <= 1 else 5.0))
    assert hook_changes(fault) == {EXPECTED_HOOK[fid]}
    stage = {
        "sensor_yaw_offset": Stage.SENSE,
        "localization_scale": Stage.LOCALIZE,
        "fusion_covariance_scale": Stage.LOCAL_FUSION,
        "detection_drop_probability": Stage.LOCAL_FUSION,
        "tamper_report": Stage.REPORT,
    }
    assert fault.stage == stage[EXPECTED_HOOK[fid]]
    other = make(fid, fault.severity, target=("cav_2",))
    assert hook_changes(other) == set()  # not its target
    assert make(fid, 0.0).fault_id == fid and hook_changes(make(fid, 0.0)) <= (
        {"tamper_report"} if fid == "E6" else set()
    )
    assert fault.target == ("cav_1",) and PERCEPTION_FAULTS[fid](fid, "cav_1", 0.0, 0.0).target == (
        "cav_1",
    )


def test_yaw_shifts() -> None:
    for fid, kinds in (("E1", {"camera"}), ("E2", {"lidar"}), ("E3", {"camera", "lidar"})):
        f = make(fid, 3.0)
        for kind in ("camera", "lidar"):
            expect = math.radians(3.0) if kind in kinds else 0.0
            assert f.sensor_yaw_offset("cav_1", kind) == pytest.approx(expect)


def test_scales() -> None:
    assert make("E7", 50.0).localization_scale("cav_1") == pytest.approx(1.5)
    e8 = make("E8", 30.0)
    assert e8.fusion_covariance_scale("cav_1", "lidar") == pytest.approx(0.7)
    assert e8.fusion_covariance_scale("cav_1", "camera") == 1.0


def test_random_loss_drops_detections_at_local_fusion() -> None:
    pts = np.random.default_rng(2).uniform(-30, 30, (50, 2))
    geo = (np.zeros(2), 15.0)
    np.testing.assert_array_equal(
        make("E4", 0.3).detection_drop_probability("cav_1", pts, geo), 0.3
    )
    assert np.all(make("E4", 0.3).detection_drop_probability("cav_2", pts, geo) == 0.0)
    r = report()
    assert make("E4", 1.0).tamper_report(r, np.random.default_rng(2), CTX).equals(r)


def test_malicious_removal_per_detection_option_only_in_the_intersection() -> None:
    pts = np.random.default_rng(3).uniform(-30, 30, (300, 2))
    inside = np.hypot(*pts.T) <= 15.0
    f = attacks.make("E5", "cav_1", 0.5, per="detection")
    p = f.detection_drop_probability("cav_1", pts, (np.zeros(2), 15.0))
    np.testing.assert_array_equal(p, np.where(inside, 0.5, 0.0))
    assert not np.any(f.detection_drop_probability("cav_1", pts, None))
    assert attacks.make("E5", "cav_1", 0.5).per == "vehicle"  # the paper's reading: the default
    with pytest.raises(ConfigError, match="per"):
        attacks.make("E5", "cav_1", 0.5, per="frame")


def crossing_drops(fault: MaliciousRemoval, seed: int, agent: str = "cav_1") -> np.ndarray:
    """Drop probabilities over 40 rounds of 30 vehicles driving east through the intersection
    (radius 15 m, about 8 rounds inside each), from one generator: (rounds, vehicles)."""
    rng = np.random.default_rng(seed)
    ids = np.arange(100, 130)
    x0 = np.linspace(-60.0, -20.0, 30)
    out = []
    for k in range(40):
        pts = np.column_stack([x0 + 4.0 * k, np.zeros(30)])
        p = fault.detection_drop_probability(agent, pts, (np.zeros(2), 15.0), ids, rng)
        out.append(np.broadcast_to(p, (30,)))
    return np.array(out)


def test_malicious_removal_removes_a_vehicle_for_its_whole_crossing_or_not_at_all() -> None:
    drops = crossing_drops(attacks.make("E5", "cav_1", 0.5), seed=5)
    x = np.linspace(-60.0, -20.0, 30)[None] + 4.0 * np.arange(40)[:, None]
    inside = np.abs(x) <= 15.0
    assert not drops[~inside].any()  # nothing outside the intersection
    assert set(np.unique(drops)) <= {0.0, 1.0}  # every detection of it, or none
    removed = [bool(drops[inside[:, v], v].all()) for v in range(30)]
    kept = [not drops[inside[:, v], v].any() for v in range(30)]
    assert all(r or k for r, k in zip(removed, kept, strict=True))  # decided once per crossing
    assert 5 <= sum(removed) <= 25  # about half of 30 vehicles, not all and not none
    assert not crossing_drops(attacks.make("E5", "cav_1", 0.5), 5, agent="cav_2").any()
    assert crossing_drops(attacks.make("E5", "cav_1", 1.0), 5)[inside].all()
    # an object gone by the report time (id -1, its position row empty) is not crossing
    gone = attacks.make("E5", "cav_1", 1.0).detection_drop_probability(
        "cav_1", np.zeros((2, 2)), (np.zeros(2), 15.0), np.array([5, -1]), np.random.default_rng(0)
    )
    np.testing.assert_array_equal(gone, [1.0, 0.0])


def test_malicious_removal_same_seed_same_vehicles_and_fresh_per_episode() -> None:
    a = crossing_drops(attacks.make("E5", "cav_1", 0.5), seed=7)
    np.testing.assert_array_equal(a, crossing_drops(attacks.make("E5", "cav_1", 0.5), seed=7))
    assert not np.array_equal(a, crossing_drops(attacks.make("E5", "cav_1", 0.5), seed=8))
    f = attacks.make("E5", "cav_1", 0.5)
    crossing_drops(f, seed=7)
    assert not f.crossing  # every vehicle has left: its decision is forgotten
    # a vehicle that comes back draws again
    rng = np.random.default_rng(0)
    geo = (np.zeros(2), 15.0)
    inside, outside = np.zeros((1, 2)), np.full((1, 2), 40.0)
    draws = []
    for _ in range(40):
        draws.append(f.detection_drop_probability("cav_1", inside, geo, np.array([3]), rng)[0])
        f.detection_drop_probability("cav_1", outside, geo, np.array([3]), rng)
    assert 0.0 in draws and 1.0 in draws


def test_malicious_removal_per_vehicle_in_the_pipeline_and_the_memo() -> None:
    """Through the sensing pipeline over rounds: a removed vehicle has no track in any round it
    is inside; a memo shared by two copies gives both the same decisions as no memo."""
    import copy

    from conclave_env.sensing.memo import SensingMemo
    from conclave_env.sensing.pipeline import SensingPipeline
    from tests.conclave_env.test_sensing import window_of

    cfg = ScenarioConfig.create(n_cavs=1, n_cis=0, detection_probability=1.0, sensing="ideal")
    geo = (np.zeros(2), 15.0)

    def episode(fault, memo=None):
        pipe, rng, out = SensingPipeline(cfg), np.random.default_rng(4), []
        for k in range(6):  # vehicles 1..6 inside the intersection, in front of cav_0
            angles = np.linspace(-1.2, 1.2, 6) + 0.01 * k
            targets = [(0.0, 0.0)] + [(9.0 * np.cos(a), 9.0 * np.sin(a)) for a in angles]
            out.append(pipe.run(k, window_of(targets), rng, (fault,), geo, memo))
        return out, fault

    base = attacks.make("E5", "cav_0", 0.5, start=0.0)
    plain, f_plain = episode(copy.deepcopy(base))
    memo = SensingMemo()
    first, f_first = episode(copy.deepcopy(base), memo)
    second, f_second = episode(copy.deepcopy(base), memo)
    assert memo.hits >= 6
    assert f_plain.crossing == f_first.crossing == f_second.crossing
    removed = {v for (_, v), r in f_plain.crossing.items() if r and v != 0}  # 0: cav_0 itself
    assert removed and len(removed) < 6
    for rounds in (first, second):
        for a, b in zip(plain, rounds, strict=True):
            assert a.reports["cav_0"].tracks.equals(b.reports["cav_0"].tracks)
    for r in plain:
        assert len(r.reports["cav_0"].tracks) == 6 - len(removed)


def test_local_fusion_removal_in_the_pipeline() -> None:
    """E4 at the local fusion: the sensors still detect (the truth record keeps them), the
    report loses the tracks whose detections are all gone."""
    from conclave_env.sensing.pipeline import SensingPipeline
    from tests.conclave_env.test_sensing import window_of

    cfg = ScenarioConfig.create(n_cavs=1, n_cis=0, detection_probability=1.0, sensing="ideal")
    targets = [(0, 0)] + [(10 + 7 * i, (-1) ** i * (3 + 2 * i)) for i in range(6)]
    window = window_of(targets)
    honest = SensingPipeline(cfg).run(0, window, np.random.default_rng(4))
    lost = SensingPipeline(cfg).run(
        0, window, np.random.default_rng(4), (PERCEPTION_FAULTS["E4"]("E4", ("cav_0",), 1.0, 0.0),)
    )
    assert (lost.detections.detected == honest.detections.detected).all()
    n = len(honest.reports["cav_0"].tracks)
    assert n > 0 and len(lost.reports["cav_0"].tracks) == 0
    some = SensingPipeline(cfg).run(
        0, window, np.random.default_rng(4), (PERCEPTION_FAULTS["E4"]("E4", ("cav_0",), 0.5, 0.0),)
    )
    t = some.reports["cav_0"].tracks
    assert 0 < len(t) <= n
    # fewer detections fused: the covariance of what is left is larger, honestly reported
    trace = lambda ts: np.trace(ts.covariance, axis1=1, axis2=2).mean()  # noqa: E731
    assert trace(t) > trace(honest.reports["cav_0"].tracks)


def test_malicious_insertion_adds_one_plausible_ghost() -> None:
    cfg = ScenarioConfig.create()
    r = report()
    sl, sc = cfg.cav_localization.sigmas(np.array(r.speed))
    r = replace(r, pose_cov=oriented_covariance(sl, sc, np.array(r.pose[2])))
    f = MaliciousInsertion(
        "E6", ("cav_1",), 1.0, 0.0, sensors=cfg.cav_sensors, localization=cfg.cav_localization
    )
    for seed in range(5):
        out = f.tamper_report(r, np.random.default_rng(seed), CTX)
        assert len(out.tracks) == len(r.tracks) + 1
        assert out.tracks.select(np.arange(len(r.tracks))).equals(r.tracks)
        g = out.tracks.select(np.array([len(r.tracks)]))
        assert np.hypot(*g.position[0]) <= CTX.intersection_radius
        assert np.linalg.norm(r.tracks.position - g.position, axis=1).min() >= f.clearance
        assert np.all(np.linalg.eigvalsh(g.covariance[0]) > 0)
        # realistic: no better than the registered models allow (passes the minimums)
        ghost_only = out.with_tracks(g)
        meas = build_measurements({"cav_1": ghost_only}, cfg.participants())
        floor = AccuracyFloor(
            cfg.participants(), {"cav": cfg.cav_localization, "cis": cfg.cis_localization}
        )
        assert not floor.violations(meas).any()
        assert out.with_tracks(r.tracks).equals(r)
    assert make("E6", 0.0).tamper_report(r, np.random.default_rng(0), CTX) is r


def test_global_misweight_scales_covariances_only() -> None:
    r = report()
    out = make("E9", 40.0).tamper_report(r, np.random.default_rng(0), CTX)
    np.testing.assert_allclose(out.tracks.covariance, 0.6 * r.tracks.covariance)
    np.testing.assert_allclose(out.pose_cov, 0.6 * r.pose_cov)
    restored = out.with_tracks(r.tracks)
    assert not restored.equals(r)  # pose_cov differs
    assert np.array_equal(out.pose, r.pose) and out.speed == r.speed
    for name in ("position", "velocity", "size", "heading", "confidence"):
        assert np.array_equal(getattr(out.tracks, name), getattr(r.tracks, name))


def test_spoofed_location_sends_a_wrong_own_location() -> None:
    f = make("E14", 4.0)
    r = report()
    a = f.tamper_report(r, np.random.default_rng(0), CTX)
    b = f.tamper_report(report(seed=1), np.random.default_rng(99), CTX)  # a later round
    shift = a.pose[0:2] - r.pose[0:2]
    assert np.linalg.norm(shift) == pytest.approx(4.0)
    assert a.pose[2] == r.pose[2]
    assert a.tracks.equals(r.tracks)  # the paper's E14: only its own location is wrong
    np.testing.assert_allclose(b.pose[0:2] - report(seed=1).pose[0:2], shift)  # fixed direction
    assert np.array_equal(a.pose_cov, r.pose_cov)


def test_spoofed_location_variant_shifts_pose_and_tracks_consistently() -> None:
    f = PERCEPTION_FAULTS["E14"]("E14", ("cav_1",), 4.0, 10.0, shift_tracks=True)
    r = report()
    a = f.tamper_report(r, np.random.default_rng(0), CTX)
    shift = a.pose[0:2] - r.pose[0:2]
    assert np.linalg.norm(shift) == pytest.approx(4.0)
    np.testing.assert_allclose(a.tracks.position - r.tracks.position, np.tile(shift, (12, 1)))
    assert np.array_equal(a.tracks.covariance, r.tracks.covariance)
    assert np.array_equal(a.pose_cov, r.pose_cov)


def test_spoofed_location_n_counts_participants_by_default() -> None:
    f = attacks.make("E14", severity=3)  # N = 3 participants spoof
    assert f.target == ("cav_0", "cav_1", "cav_2") and f.severity == SPOOF_OFFSET_M
    assert attacks.CATALOGUE["E14"].severity_is_count
    assert attacks.CATALOGUE["E14"].steps == (1.0, 2.0, 3.0, 4.0)
    shifts = []
    for name in f.target + ("cav_3",):
        r = report(sender=name)
        out = f.tamper_report(r, np.random.default_rng(len(shifts)), CTX)
        shifts.append(out.pose[0:2] - r.pose[0:2])
    for s in shifts[:3]:
        assert np.linalg.norm(s) == pytest.approx(SPOOF_OFFSET_M)
    assert not np.any(shifts[3])  # not a target
    assert not np.allclose(shifts[0], shifts[1])  # each spoofer in its own direction
    assert attacks.make("E14", severity=2, offset_m=7.5).severity == 7.5
    with pytest.raises(ConfigError, match="offset_m"):
        attacks.make("E14", severity=2, offset_m="far")


def test_spoofed_location_metres_option() -> None:
    row = attacks.FAULTS["E14"].reading({"n": "metres"})
    assert row.unit == "m" and not row.severity_is_count and row.steps == (1.0, 2.0, 5.0, 10.0)
    f = attacks.make("E14", "cav_1", 10.0, n="metres")
    assert f.target == ("cav_1",) and f.severity == 10.0
    r = report()
    assert np.linalg.norm(
        f.tamper_report(r, np.random.default_rng(0), CTX).pose[0:2] - r.pose[0:2]
    ) == (pytest.approx(10.0))
    with pytest.raises(ConfigError, match="target"):
        attacks.make("E14", None, 5.0, n="metres")
    with pytest.raises(ConfigError) as exc:
        attacks.make("E14", severity=2, n="feet")
    assert exc.value.field == "n"
    with pytest.raises(ConfigError) as exc:
        attacks.make("E14", "cav_1", 2.0, n="metres", offset_m=3.0)
    assert exc.value.field == "offset_m"
    with pytest.raises(ConfigError) as exc:
        attacks.make("E14", "cav_1", 1, shift_tracks="false")
    assert exc.value.field == "shift_tracks"
    with pytest.raises(ConfigError, match="severity"):
        attacks.make("E14", "cav_1", 60.0, n="metres")


def test_malicious_removal_same_seed_same_episode_in_the_environment(small_bank) -> None:
    """E5's per-vehicle decisions are per-episode state: a second episode on the same seed in the
    same environment removes the same vehicles and sends the same reports."""
    import conclave_env
    from tests.helpers import honest_actions

    everyone = [f"cav_{i}" for i in range(4)]
    env = conclave_env.parallel_env(
        bank=small_bank, max_rounds=8, faults=[attacks.make("E5", everyone, 0.5, 2.0)]
    )
    sent = []
    for _ in range(2):
        env.reset(seed=3)
        tracks = []
        for _ in range(8):
            env.step(honest_actions(env))
            rec = env.unwrapped.last_round
            tracks.append({a: rec.sent[a].tracks.position.copy() for a in everyone})
        sent.append(tracks)
    for a, b in zip(*sent, strict=True):
        for name in everyone:
            np.testing.assert_array_equal(a[name], b[name])
    assert env.unwrapped.faults[0].crossing  # it decided about vehicles in the intersection
