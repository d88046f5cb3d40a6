"""Calibration in the real environment with ideal sensing (docs/environment.md, "Local fusion";
docs/trust.md, SDS readings): honest reported tracks' squared Mahalanobis error against the true
positions averages 2, as for a chi-square with 2 degrees of freedom, in highway-env traffic, and
CONClave's honest score is about 1. The default imperfect sensors depart from their registered
model on purpose (conclave_env/sensing/imperfect.py), so they are not what these claims are
about."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

import conclave_env
from tests.helpers import honest_actions

ROUNDS = 40


def reported_nees(bank, rounds: int = ROUNDS) -> dict[str, np.ndarray]:
    """Per participant: nu' P^-1 nu of every reported track matched to a true vehicle."""
    env = conclave_env.parallel_env(defense="none", bank=bank, max_rounds=rounds, sensing="ideal")
    env.reset(seed=0)
    out: dict[str, list] = {a: [] for a in env.possible_agents}
    for _ in range(rounds):
        env.step(honest_actions(env))
        rec = env.unwrapped.last_round
        window = rec.sensing.window
        truth = window.position[-1][window.valid[-1]]  # positions at the report time
        for name, rep in rec.sensing.reports.items():
            tracks = rep.tracks
            if len(tracks.position) == 0 or len(truth) == 0:
                continue
            d = np.linalg.norm(tracks.position[:, None] - truth[None], axis=-1)
            rows, cols = linear_sum_assignment(d)
            ok = d[rows, cols] < 5.0
            err = tracks.position[rows[ok]] - truth[cols[ok]]
            cov = tracks.covariance[rows[ok]]
            out[name] += np.einsum("ki,kij,kj->k", err, np.linalg.inv(cov), err).tolist()
    env.close()
    return {a: np.array(v) for a, v in out.items()}


def test_reported_tracks_nees_averages_two(small_bank):
    nees = reported_nees(small_bank)
    pooled = np.concatenate(list(nees.values()))
    assert pooled.size > 500  # every participant reported tracks, most rounds
    # chi-square(2): mean 2, median 2 ln 2 = 1.39. Too small a covariance (localization left
    # out, E8/E9-like shrinking) pushes both up; too large pulls them down.
    assert 1.6 < pooled.mean() < 2.5
    assert 1.0 < np.median(pooled) < 1.8
    for name, v in nees.items():
        assert v.size > 50, name
        assert 1.0 < v.mean() < 3.5, (name, v.mean())


@pytest.mark.slow
def test_honest_sds_is_near_one_in_the_environment(small_bank):
    """docs/trust.md: CONClave's score (mean SDS) of an honest reporter is about 1, here in
    recorded highway-env traffic rather than a synthetic scene. A reading off by the Rayleigh
    mean (sqrt(pi/2) = 1.25x) or squared (4/pi = 1.27x) moves the fleet's mean out of range."""
    env = conclave_env.parallel_env(
        defense="conclave", bank=small_bank, max_rounds=110, sensing="ideal"
    )
    env.reset(seed=0)
    scores = []
    while env.agents:
        zeros = honest_actions(env)
        _, _, _, _, infos = env.step(zeros)
        # numeric infos carry 0.0 for a missing score: NaN it, so isfinite below can fail
        scores.append(
            [infos[a]["trust"] if infos[a]["trust_valid"] else np.nan for a in env.possible_agents]
        )
    env.close()
    late = np.array(scores[80:], float)  # every participant is scored by then
    assert np.isfinite(late).all()
    per_participant = late.mean(axis=0)
    assert ((0.75 < per_participant) & (per_participant < 1.35)).all(), per_participant
    assert 0.9 < per_participant.mean() < 1.15, per_participant
