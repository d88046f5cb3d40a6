"""Score buffers, the online flag rule, and the trust-stage interface."""

from __future__ import annotations

import numpy as np
from defense_synth import ring_participants, static_reports

from conclave_env.defense.base import FusedTracks
from conclave_env.defense.online_flag import OnlineFlag
from conclave_env.defense.trust_base import ScoreBuffer, TrustOutcome, TrustStage
from conclave_env.defense.trust_conclave import ConclaveTrust
from conclave_env.defense.trust_trupercept import TruPerceptTrust


def test_buffer_revolves_and_means() -> None:
    b = ScoreBuffer(2, capacity=4)
    b.push(np.array([0, 0, 1]), np.array([1.0, 2.0, 5.0]))
    assert np.isnan(b.mean(2)).all()
    np.testing.assert_allclose(b.mean(0), [1.5, 5.0])
    added = b.push(np.array([0, 0, 0, 0, 1]), np.array([3.0, 4.0, 5.0, 6.0, 7.0]))
    assert added.tolist() == [4, 1]
    np.testing.assert_allclose(b.mean(3), [4.5, np.nan])  # last four of 1..6
    # mean() is cached per buffer version: the same question after a push gets a new answer
    np.testing.assert_allclose(b.mean(0), [4.5, 6.0])
    b.push(np.array([1]), np.array([2.0]))
    np.testing.assert_allclose(b.mean(0), [4.5, 14.0 / 3])
    assert b.mean(1)[1] == b.mean(0)[1] and np.isnan(b.mean(3)[1])  # more than min_frames
    assert b.count.tolist() == [4, 3]


def test_online_flag_change_detector_latches_and_releases() -> None:
    flag = OnlineFlag(3, higher_is_worse=True, ratio=1.2, lookback=10, release=1.1)
    base = np.array([1.0, 1.3, 0.9])  # heterogeneous honest scores: nobody flagged
    for _ in range(30):
        assert not flag.update(base).any()
    risen = base * np.array([1.0, 1.25, 1.0])
    assert flag.update(risen).tolist() == [False, True, False]
    for _ in range(30):  # a persistent fault stays flagged after the lookback has passed
        assert flag.update(risen).tolist() == [False, True, False]
    for _ in range(3):
        out = flag.update(base)
    assert not out.any()  # back within 1.1x of the reference: released


def test_online_flag_falling_scores_and_fleet_check() -> None:
    flag = OnlineFlag(4, higher_is_worse=False, ratio=1.25, lookback=5)
    s = np.array([0.6, 0.55, 0.5, 0.62])
    for _ in range(10):
        assert not flag.update(s).any()
    assert flag.update(s * np.array([1, 1, 0.79, 1])).tolist() == [False, False, True, False]
    # faulty from the start: no clean history, the fleet check catches it
    fresh = OnlineFlag(4, higher_is_worse=True, lookback=5)
    assert fresh.update(np.array([1.0, 1.05, 2.0, 0.95])).tolist() == [False, False, True, False]
    assert not fresh.update(np.array([1.0, np.nan, np.nan, np.nan])).any()  # too few scores


def test_stages_implement_the_interface_with_missing_senders() -> None:
    rng = np.random.default_rng(0)
    infos, poses = ring_participants(5)
    truth = np.array([[0.0, 0.0], [10.0, 5.0]])
    for stage in (ConclaveTrust(), TruPerceptTrust()):
        assert isinstance(stage, TrustStage)
        stage.reset(infos, rng)
        reports = static_reports(rng, infos, poses, truth)
        del reports["cis_3"]
        out = stage.score(0, 0.0, reports)
        assert isinstance(out, TrustOutcome) and isinstance(out.fused, FusedTracks)
        assert set(out.trust) == set(out.flagged) == set(out.reasons) == {i.name for i in infos}
        assert out.frames["cis_3"] == 0 and not out.flagged["cis_3"]
        assert len(out.fused) == 2 and out.track_ids.shape == (2,)
        assert not out.contributors[:, 3].any()
