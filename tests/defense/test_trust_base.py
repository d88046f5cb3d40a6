"""Score buffers, the online flag rule, and the trust-stage interface."""

from __future__ import annotations

import numpy as np
from defense_synth import ring_participants, static_reports

from conclave_env.defense.base import FusedTracks
from conclave_env.defense.trust_base import ScoreBuffer, TrustOutcome, TrustStage, median_flags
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
    assert b.count.tolist() == [4, 2]


def test_median_flag_rule() -> None:
    s = np.array([1.0, 1.05, 0.98, 1.3, np.nan])
    assert median_flags(s, 1.2, True).tolist() == [False, False, False, True, False]
    assert median_flags(np.array([1.0, 2.0, np.nan]), 1.2, True).tolist() == [False] * 3
    t = np.array([0.6, 0.62, 0.3, 0.59])
    assert median_flags(t, 0.8, False).tolist() == [False, False, True, False]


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
