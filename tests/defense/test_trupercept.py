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


def one_round(stage, rounds: int = 1):
    infos, poses = ring_participants(3)
    rng = np.random.default_rng(0)
    stage.reset(infos, rng)
    for k in range(rounds):
        out = stage.score(
            k, float(k), static_reports(rng, infos, poses, OBJ, k, detect=DETECT, confidence=CONF)
        )
    return out


def test_reimplementation_frames() -> None:
    stage = TruPerceptTrust()
    out = one_round(stage)
    buf = stage.buffer
    frames = [buf.data[p, : buf.count[p]].tolist() for p in range(3)]
    # per detection: sum of the others' vis * conf over the others' vis (vis = 1 here)
    np.testing.assert_allclose(frames[0], [(0.6 + 0.3) / 2, (0.6 + 0.0) / 2])
    np.testing.assert_allclose(frames[1], [(0.9 + 0.3) / 2, (0.9 + 0.0) / 2])
    np.testing.assert_allclose(frames[2], [(0.9 + 0.6) / 2, 0.0])  # missed object: a 0 frame
    assert all(np.isnan(v) for v in out.trust.values())  # fewer than 100 frames


def test_reimplementation_score_and_weight() -> None:
    stage = TruPerceptTrust(min_frames=5)
    out = one_round(stage, rounds=4)
    assert out.trust["cis_2"] == pytest.approx(0.375)
    assert out.trust["cis_0"] == pytest.approx(0.375)
    assert out.trust["cis_1"] == pytest.approx(0.525)
    assert out.weights["cis_1"] == pytest.approx(round(1 / 0.525 / 0.05) * 0.05)  # 5 % steps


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


def test_low_iou_is_not_a_match() -> None:
    c = np.zeros((3, 2))
    s = np.tile([4.5, 1.8], (3, 1))
    iou = aligned_iou(c, s, np.zeros(3), np.array([[0.0, 0.0], [2.25, 0.0], [0.0, 1.8]]), s)
    np.testing.assert_allclose(iou, [1.0, 1 / 3, 0.0])
    stage = TruPerceptTrust()
    infos, poses = ring_participants(3)
    rng = np.random.default_rng(2)
    stage.reset(infos, rng)
    reports = static_reports(rng, infos, poses, OBJ, 0, offset={"cis_2": np.array([0.0, 1.6])})
    stage.score(0, 0.0, reports)
    # cis_2's boxes are offset by 1.6 m across (IoU < 0.5): they count as misses
    assert stage.buffer.data[2, : stage.buffer.count[2]].max() == 0.0


def test_no_trust_fuses_everything_unweighted() -> None:
    stage = NoTrust()
    out = one_round(stage, rounds=2)
    assert set(out.weights.values()) == {1.0}
    assert all(np.isnan(v) for v in out.trust.values())
    assert not any(out.flagged.values())
    assert len(out.fused) == 2
