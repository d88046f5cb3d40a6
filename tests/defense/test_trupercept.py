"""TruPercept's rules on hand-made cases, and the no-trust baseline."""

from __future__ import annotations

import numpy as np
import pytest
from defense_synth import omni_sensor, ring_participants, static_reports

from conclave_env.defense.base import ParticipantInfo
from conclave_env.defense.trust_base import NoTrust
from conclave_env.defense.trust_trupercept import TruPerceptTrust, aligned_iou

OBJ = np.array([[0.0, 8.0], [0.0, -8.0]])
CONF = {"cis_0": 0.9, "cis_1": 0.6, "cis_2": 0.3}
DETECT = np.array([[True, True], [True, True], [True, False]])  # cis_2 misses object 1


def one_round(stage, rounds: int = 1, n: int = 3, detect=DETECT, conf=CONF, offset=None):
    infos, poses = ring_participants(n)
    rng = np.random.default_rng(0)
    stage.reset(infos, rng)
    for k in range(rounds):
        reports = static_reports(
            rng, infos, poses, OBJ, k, detect=detect, confidence=conf, offset=offset
        )
        out = stage.score(k, float(k), reports)
    return out


def frames_of(stage) -> list[list[float]]:
    buf = stage.buffer
    return [buf.data[p, : buf.count[p]].tolist() for p in range(buf.data.shape[0])]


def test_reimplementation_rates_by_the_other_reporters_only() -> None:
    stage = TruPerceptTrust(warmup_s=0.0)
    out = one_round(stage)
    frames = frames_of(stage)
    # per detection: the other REPORTERS' vis * conf over their vis (vis = 1 here); cis_2 did
    # not detect object 1, so it adds nothing to the others' rating of it
    np.testing.assert_allclose(frames[0], [(0.6 + 0.3) / 2, 0.6])
    np.testing.assert_allclose(frames[1], [(0.9 + 0.3) / 2, 0.9])
    # object 1 has 2 reporters and is not confirmed: no missed-object frame for cis_2
    np.testing.assert_allclose(frames[2], [(0.9 + 0.6) / 2])
    assert all(np.isnan(v) for v in out.trust.values())  # fewer than 100 frames


def test_missed_frames_only_for_strong_tracks_not_reported() -> None:
    detect = np.array([[True, True]] * 3 + [[True, False]])  # cis_3 misses object 1
    conf = {"cis_0": 0.9, "cis_1": 0.9, "cis_2": 0.9, "cis_3": 0.9}
    fixed = TruPerceptTrust(warmup_s=0.0)
    one_round(fixed, rounds=4, n=4, detect=detect, conf=conf)
    f = frames_of(fixed)
    # object 1 is confirmed after 2 rounds (3 reporters): cis_3 gets a 0 in rounds 2 and 3
    assert f[3].count(0.0) == 2
    assert all(0.0 not in f[p] for p in range(3))
    authors = TruPerceptTrust(warmup_s=0.0, missed="authors")
    one_round(authors, rounds=4, n=4, detect=detect, conf=conf)
    g = frames_of(authors)
    # the authors' bug: a 0 for every strong visible track, reported or not, 2 rounds; cis_1
    # (0, 30) and cis_3 (0, -30) each see one object only (the other hides behind it)
    assert [g[p].count(0.0) for p in range(4)] == [4, 2, 4, 2]


def test_no_frames_before_the_warm_up() -> None:
    stage = TruPerceptTrust(warmup_s=3.0)
    one_round(stage, rounds=5)
    # rounds at t = 0, 1, 2 are inside the warm-up; t = 3, 4 each add cis_0's two frames
    assert stage.buffer.count.tolist() == [4, 4, 2]


def test_cav_poses_are_neither_scored_nor_rating() -> None:
    infos, poses = ring_participants(3)
    cav = ParticipantInfo("cav_0", "cav", (omni_sensor(),))
    infos = (cav,) + infos
    poses = np.vstack([[0.0, 0.0, 0.0], poses])
    stage = TruPerceptTrust(warmup_s=0.0)
    rng = np.random.default_rng(1)
    stage.reset(infos, rng)
    detect = np.array([[False], [True], [True], [True]])
    conf = {"cis_0": 0.8, "cis_1": 0.5, "cis_2": 0.2}
    reports = static_reports(rng, infos, poses, poses[:1, 0:2], 0, detect=detect, confidence=conf)
    stage.score(0, 0.0, reports)
    f = frames_of(stage)
    assert f[0] == []  # the CAV's pose is not a scored detection
    np.testing.assert_allclose(f[1], [(0.5 + 0.2) / 2])  # no owner term (the CAV's own 1)


def test_score_and_weight_relative_to_the_first_score() -> None:
    stage = TruPerceptTrust(min_frames=3, warmup_s=0.0)
    out = one_round(stage, rounds=2)
    assert np.isnan(out.trust["cis_2"])  # 2 frames
    out = one_round(stage, rounds=4)
    assert out.trust["cis_1"] == pytest.approx(0.75)
    assert out.trust["cis_0"] == pytest.approx(0.525)
    # the first score is each participant's reference: an unchanged score weighs 1
    assert out.weights["cis_1"] == pytest.approx(1.0)
    stage.reference[1] = 0.9  # a score fallen to 0.75 / 0.9 of the reference
    w, _ = stage._fusion_weights()
    assert w[1] == pytest.approx(round(0.9 / 0.75 / 0.05) * 0.05)  # 5 % steps


def test_original_rule() -> None:
    stage = TruPerceptTrust(rule="original")
    out = one_round(stage)
    # m = clip(sum c e / sum c), e = conf if detected else -1; T = sum s m / sum s
    t0 = (0.9 * (0.6 + 0.3) / 2 + 0.9 * (0.6 - 1.0) / 2) / 1.8
    t1 = (0.6 * (0.9 + 0.3) / 2 + 0.6 * (0.9 - 1.0) / 2) / 1.2
    assert out.trust["cis_0"] == pytest.approx(t0)
    assert out.trust["cis_1"] == pytest.approx(t1)
    assert out.trust["cis_2"] == pytest.approx((0.9 + 0.6) / 2)


def test_original_rule_own_vehicle_and_default() -> None:
    infos, poses = ring_participants(2)
    cav = ParticipantInfo("cav_0", "cav", (omni_sensor(),))
    infos = (cav,) + infos
    poses = np.vstack([[0.0, 0.0, 0.0], poses])
    stage = TruPerceptTrust(rule="original")
    rng = np.random.default_rng(1)
    stage.reset(infos, rng)
    detect = np.array([[False], [True], [True]])
    reports = static_reports(
        rng, infos, poses, poses[:1, 0:2], 0, detect=detect, confidence={"cis_0": 0.8, "cis_1": 0.5}
    )
    out = stage.score(0, 0.0, reports)
    # cis_0's detection of the CAV: cis_1 (0.5) and the CAV rating itself (1 with certainty 1)
    assert out.trust["cis_0"] == pytest.approx((0.5 + 1.0) / 2)
    assert out.trust["cav_0"] == pytest.approx((0.8 + 0.5) / 2)  # its pose, rated by others
    stage.reset(infos, rng)
    empty = static_reports(rng, infos, poses, np.zeros((0, 2)), 0)
    assert stage.score(0, 0.0, {"cis_0": empty["cis_0"]}).trust["cis_1"] == 0.5


def test_original_rule_nobody_to_rate_is_a_zero() -> None:
    infos, poses = ring_participants(2)
    stage = TruPerceptTrust(rule="original")
    rng = np.random.default_rng(3)
    stage.reset(infos, rng)
    reports = static_reports(rng, infos, poses, OBJ, 0)
    out = stage.score(0, 0.0, {"cis_0": reports["cis_0"]})  # cis_1 sent nothing
    assert out.trust["cis_0"] == 0.0  # m = 0 for each detection, weighted by its confidence


def test_iou_match_is_the_paper_text_option() -> None:
    c = np.zeros((3, 2))
    s = np.tile([4.5, 1.8], (3, 1))
    iou = aligned_iou(c, s, np.zeros(3), np.array([[0.0, 0.0], [2.25, 0.0], [0.0, 1.8]]), s)
    np.testing.assert_allclose(iou, [1.0, 1 / 3, 0.0])
    # cis_2's boxes are offset by 1 m across (IoU < 0.5 with the track, but the same track)
    off = {"cis_2": np.array([0.0, 1.0])}
    every = np.ones((3, 2), bool)
    paper_text = TruPerceptTrust(match="iou", warmup_s=0.0)
    one_round(paper_text, detect=every, offset=off)
    assert frames_of(paper_text)[2] == []  # no match, and not yet a strong track
    np.testing.assert_allclose(frames_of(paper_text)[0], [0.6, 0.6])  # rated by cis_1 only
    default = TruPerceptTrust(warmup_s=0.0)
    one_round(default, detect=every, offset=off)
    np.testing.assert_allclose(frames_of(default)[2], [0.75, 0.75])  # the track is the match
    np.testing.assert_allclose(frames_of(default)[0], [0.45, 0.45])


def test_no_trust_fuses_everything_unweighted() -> None:
    stage = NoTrust()
    out = one_round(stage, rounds=2)
    assert set(out.weights.values()) == {1.0}
    assert all(np.isnan(v) for v in out.trust.values())
    assert not any(out.flagged.values())
    assert len(out.fused) == 2
