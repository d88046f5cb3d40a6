"""CONClave trust scoring: SDS calibration, rule of three, misses, voting, minimums, flags."""

from __future__ import annotations

import numpy as np
import pytest
from defense_synth import ring_participants, static_reports
from scipy.stats import rice

from conclave_env.defense.trust_conclave import RAYLEIGH_MEAN, ConclaveTrust

GRID = np.array([[x, y] for x in (-12.0, 0.0, 12.0) for y in (-12.0, 0.0, 12.0)])


def run_static(stage, infos, poses, rounds, rng, truth=GRID, **kw):
    sds, who, outs = [], [], []
    for k in range(rounds):
        out = stage.score(k, float(k), static_reports(rng, infos, poses, truth, k, **kw))
        sds.append(stage.last_sds)
        who.append(stage.last_sds_reporter)
        outs.append(out)
    return np.concatenate(sds), np.concatenate(who), outs


@pytest.mark.parametrize("reading", ["nees", "distance"])
def test_honest_calibrated_sds_averages_one(reading: str) -> None:
    rng = np.random.default_rng(0)
    infos, poses = ring_participants(8)
    stage = ConclaveTrust(accuracy_ratio=0.0, sds=reading)
    stage.reset(infos, rng)
    sds, _, outs = run_static(stage, infos, poses, 30, rng)
    assert sds.size > 1500
    assert abs(sds.mean() - 1.0) < 0.05  # documented expectation: 1
    if reading == "nees":  # chi-square(2) / 2 is exponential: second moment 2
        assert abs(np.mean(sds**2) / 2 - 1.0) < 0.12
    else:  # Rayleigh / its mean: the square is chi-square(2) / 2 again
        assert abs(np.mean(sds**2) * RAYLEIGH_MEAN**2 / 2 - 1.0) < 0.08
    assert not any(outs[-1].flagged.values())


@pytest.mark.parametrize("factor", [0.5, 0.25])
def test_nees_reading_rises_as_the_variance_ratio(factor: float) -> None:
    """A reporter claiming ``factor`` x its true covariance R: NEES ~ (R + P) / (f R + P), with P
    its reference's covariance, between the value at P = R / 7 (7 equal others) and 1 / f."""
    out = {}
    for reading in ("nees", "distance"):
        rng = np.random.default_rng(4)
        infos, poses = ring_participants(8)
        stage = ConclaveTrust(accuracy_ratio=0.0, sds=reading, floor=False)
        stage.reset(infos, rng)
        sds, who, _ = run_static(stage, infos, poses, 25, rng, cov_scale={"cis_0": factor})
        out[reading] = sds[who == 0].mean()
    equal = (1 + 1 / 7) / (factor + 1 / 7)
    assert 0.95 * equal <= out["nees"] <= 1 / factor
    # the distance form rises only about as the square root
    assert 0.95 * np.sqrt(equal) <= out["distance"] <= 1.1 * np.sqrt(out["nees"])


@pytest.mark.parametrize("k", [1.0, 2.0, 4.0])
def test_shift_of_k_sigma_raises_sds_accordingly(k: float) -> None:
    """A report shifted by k of its own sigmas: SDS ~ E[Rice(k')] / sqrt(pi/2), k' ~ 0.94 k."""
    rng = np.random.default_rng(1)
    infos, poses = ring_participants(8)
    stage = ConclaveTrust(accuracy_ratio=0.0, sds="distance")
    stage.reset(infos, rng)
    # shift cis_0's reports along its line of sight by k sigma_along
    rel = GRID - poses[0, 0:2]
    d = np.linalg.norm(rel, axis=1)
    s = infos[0].sensors[0]
    sigma = np.sqrt((s.b_d + s.x_d * d) ** 2 + 0.01**2)
    shift = k * sigma[:, None] * rel / d[:, None]
    sds, who, _ = run_static(stage, infos, poses, 25, rng, offset={"cis_0": shift})
    mine = sds[who == 0]
    others = sds[who != 0]
    expected = rice.mean(k * np.sqrt(7 / 8)) / RAYLEIGH_MEAN
    assert abs(mine.mean() - expected) < 0.12 * expected
    assert mine.mean() - others.mean() > 0.5 * (expected - 1.0)


def test_rule_of_three_needs_three_reporters() -> None:
    rng = np.random.default_rng(2)
    infos, poses = ring_participants(3)
    detect = np.ones((3, len(GRID)), bool)
    detect[2, :4] = False  # objects 0-3: two reporters (still voted existing, 2 to 1)
    stage = ConclaveTrust(accuracy_ratio=0.0)
    stage.reset(infos, rng)
    for k in range(3):
        out = stage.score(k, float(k), static_reports(rng, infos, poses, GRID, k, detect=detect))
        # only objects 4-8 count, one frame per reporter each; no miss frames for cis_2
        assert np.bincount(stage.last_sds_reporter, minlength=3).tolist() == [5, 5, 5]
        assert out.frames == {"cis_0": 5, "cis_1": 5, "cis_2": 5}
    assert len(out.fused) == len(GRID)  # undecided tracks are output once confirmed


def test_rule_of_three_accuracy_condition() -> None:
    rng = np.random.default_rng(3)
    infos, poses = ring_participants(6)
    for ratio, expect_frames in ((1e3, False), (1.0, True)):
        stage = ConclaveTrust(accuracy_ratio=ratio)
        stage.reset(infos, rng)
        sds, _, _ = run_static(stage, infos, poses, 3, rng)
        assert (sds.size > 0) == expect_frames
    # the literal sigma reading needs about nine equal co-observers: far fewer frames pass
    counts = {}
    for on in ("variance", "sigma"):
        stage = ConclaveTrust(accuracy_ratio=3.0, accuracy_on=on)
        stage.reset(infos, rng)
        counts[on] = run_static(stage, infos, poses, 3, rng)[0].size
    assert counts["sigma"] < 0.25 * counts["variance"]


def test_missed_detection_frames() -> None:
    rng = np.random.default_rng(4)
    infos, poses = ring_participants(6)
    detect = np.ones((6, len(GRID)), bool)
    detect[0, 8] = False  # cis_0 never reports the object at (12, 12), in its clear view
    stage = ConclaveTrust(accuracy_ratio=0.0)
    stage.reset(infos, rng)
    rounds = 6
    for k in range(rounds):
        stage.score(k, float(k), static_reports(rng, infos, poses, GRID, k, detect=detect))
    buf = stage.buffer
    rho0 = np.sum(buf.data[0, : buf.count[0]] == stage.rho)
    assert rho0 == rounds - 2  # every round once the track is confirmed (two rounds seen)
    for p in range(1, 6):
        assert np.sum(buf.data[p, : buf.count[p]] == stage.rho) == 0


def test_existence_vote_removes_a_ghost() -> None:
    rng = np.random.default_rng(5)
    infos, poses = ring_participants(6)
    ghost = np.array([[0.0, -20.0]])
    stage = ConclaveTrust(accuracy_ratio=0.0)
    stage.reset(infos, rng)
    for k in range(4):
        out = stage.score(
            k, float(k), static_reports(rng, infos, poses, GRID, k, extra={"cis_0": ghost})
        )
        assert len(out.fused) == len(GRID)
        assert np.linalg.norm(out.fused.position - ghost, axis=1).min() > 5.0
        assert out.contributors[:, 0].sum() == len(GRID)  # cis_0's real reports still count
    buf = stage.buffer
    assert np.sum(buf.data[0, : buf.count[0]] == stage.rho) == 4
    assert all(np.sum(buf.data[p, : buf.count[p]] == stage.rho) == 0 for p in range(1, 6))


def test_below_minimum_accuracy_is_left_out() -> None:
    rng = np.random.default_rng(6)
    infos, poses = ring_participants(6)
    stage = ConclaveTrust(accuracy_ratio=0.0)
    stage.reset(infos, rng)
    for k in range(3):
        out = stage.score(
            k, float(k), static_reports(rng, infos, poses, GRID, k, cov_scale={"cis_2": 0.05})
        )
    assert out.reasons["cis_2"] == "below-minimum-accuracy"
    assert out.flagged["cis_2"] and out.excluded["cis_2"]
    assert not out.contributors[:, 2].any()
    assert stage.buffer.count[2] == 0  # not scored
    assert all(out.reasons[n] is None for n in out.reasons if n != "cis_2")


def test_score_appears_after_min_frames_and_flags_online() -> None:
    rng = np.random.default_rng(7)
    infos, poses = ring_participants(8)
    stage = ConclaveTrust(accuracy_ratio=0.0, warmup_s=10.0)
    stage.reset(infos, rng)
    rel = GRID - poses[3, 0:2]
    shift = 1.5 * rel / np.linalg.norm(rel, axis=1)[:, None]  # ~5 sigma along the line of sight
    outs = []
    for k in range(30):
        outs.append(
            stage.score(
                k, float(k), static_reports(rng, infos, poses, GRID, k, offset={"cis_3": shift})
            )
        )
    first = outs[0].trust
    assert all(np.isnan(v) for v in first.values())
    count_at_score = [k for k, o in enumerate(outs) if np.isfinite(o.trust["cis_0"])][0]
    assert count_at_score >= 100 // len(GRID)
    last = outs[-1]
    assert last.flagged["cis_3"] and last.reasons["cis_3"] == "trust"
    assert last.excluded["cis_3"] and last.weights["cis_3"] > 1.2
    assert not any(last.flagged[n] for n in last.flagged if n != "cis_3")
    assert not any(any(o.flagged.values()) for o in outs[:10])  # warm-up


@pytest.mark.parametrize("scale,caught", [(10.0, True), (1.0, False)])
def test_inflated_covariance_breaks_the_ceiling(scale: float, caught: bool) -> None:
    """enforceMinimums as the paper means it: reporting its sensors as "incredibly inaccurate"
    (covariance x 10) to dodge scoring leaves the participant out, reason above-registered-error."""
    rng = np.random.default_rng(8)
    infos, poses = ring_participants(6)
    stage = ConclaveTrust(accuracy_ratio=0.0)
    stage.reset(infos, rng)
    for k in range(3):
        reports = static_reports(rng, infos, poses, GRID, k, cov_scale={"cis_2": scale})
        out = stage.score(k, float(k), reports)
    assert out.excluded["cis_2"] == caught
    assert out.reasons["cis_2"] == ("above-registered-error" if caught else None)
    assert not any(out.flagged[n] for n in out.flagged if n != "cis_2")


def test_ceiling_is_the_worst_registered_sensor_at_the_farthest_distance() -> None:
    from conclave_env.defense.measurements import build_measurements
    from conclave_env.defense.minimums import AccuracyFloor, max_generalized_eig

    rng = np.random.default_rng(9)
    infos, poses = ring_participants(3)
    meas = build_measurements(static_reports(rng, infos, poses, GRID, 0), infos)
    floor = AccuracyFloor(infos)
    rows = np.flatnonzero(~meas.is_pose)
    ceil = floor.track_ceiling(meas, rows, floor.localization_floor(meas))
    # a static single-frame report of a one-sensor participant sits at its ceiling (the
    # covariance is the model's at the true distance, the ceiling's at the reported one)
    np.testing.assert_allclose(max_generalized_eig(meas.R[rows], ceil), 1.0, atol=0.05)
    assert (floor.check(meas) == 0).all()


def test_under_reporter_is_still_scored() -> None:
    """The rule of three's "3x as accurate" must not exempt a reporter claiming a small
    covariance: its accuracy is at worst what its registered sensors give."""
    rng = np.random.default_rng(10)
    infos, poses = ring_participants(6)
    counts = {}
    for scored in (True, False):
        stage = ConclaveTrust(under_reporter_scored=scored, floor=False)
        stage.reset(infos, rng)
        _, who, _ = run_static(stage, infos, poses, 4, rng, cov_scale={"cis_1": 0.1})
        counts[scored] = np.bincount(who, minlength=6)
    assert counts[False][1] == 0  # exempt under the claimed covariance alone
    # scored on a good share of its reports (fewer than the honest: its small claim still
    # sharpens the fused track it is compared with)
    assert counts[True][1] >= 0.3 * counts[True][[0, 2, 3, 4, 5]].mean()


def test_participant_below_minimum_range_or_fov_is_out_for_the_episode() -> None:
    """enforceMinimums on the registry (docs/trust.md): registered sensors reaching less than
    10 m or 60 degrees leave the participant out of scoring and fusion from the first round."""
    from dataclasses import replace

    from conclave_env.defense.base import ParticipantInfo

    infos, poses = ring_participants(6)
    lidar = infos[0].sensors[0]
    short = replace(lidar, range_m=8.0)
    narrow = replace(lidar, fov_deg=40.0)
    infos = tuple(
        ParticipantInfo(p.name, p.kind, (short,) if i == 2 else (narrow,) if i == 4 else p.sensors)
        for i, p in enumerate(infos)
    )
    for relaxed in (False, True):
        rng = np.random.default_rng(7)
        kw = {"min_range_m": 5.0, "min_fov_deg": 30.0} if relaxed else {}
        stage = ConclaveTrust(accuracy_ratio=0.0, **kw)
        stage.reset(infos, rng)
        for k in range(3):
            out = stage.score(k, float(k), static_reports(rng, infos, poses, GRID, k))
            for n in ("cis_2", "cis_4"):
                assert out.excluded[n] != relaxed, (relaxed, k, n)
                assert out.reasons[n] == (None if relaxed else "minimum-range-fov")
            others = [n for n in out.reasons if n not in ("cis_2", "cis_4")]
            assert all(out.reasons[n] is None for n in others)
        if not relaxed:
            assert not out.contributors[:, [2, 4]].any()
            assert stage.buffer.count[[2, 4]].tolist() == [0, 0]  # not scored


def test_fusion_weight_is_one_within_the_honest_spread_and_out_at_sds_max() -> None:
    """docs/trust.md, "Trust weights": weight 1 while the score / fleet median is below 1.1,
    that ratio above it, and left out of fusion from 1.2 (``sds_max``)."""
    infos, _ = ring_participants(7)
    stage = ConclaveTrust()
    stage.reset(infos, np.random.default_rng(0))
    means = np.array([1.0, 1.0, 1.0, 1.0, 1.05, 1.15, 1.3])  # fleet median 1
    frames = 101  # scores exist past min_frames = 100
    stage.buffer.push(np.repeat(np.arange(7), frames), np.repeat(means, frames))
    weights, left_out = stage._weights()
    np.testing.assert_allclose(weights, [1.0, 1.0, 1.0, 1.0, 1.0, 1.15, 1.3])
    assert left_out.tolist() == [False] * 6 + [True]
