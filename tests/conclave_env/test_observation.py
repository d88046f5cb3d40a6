"""The observation builder, vectorized over agents, equals the schema built agent by agent."""

from __future__ import annotations

import numpy as np
import pytest

from conclave_env.defense.base import FusedTracks, ParticipantVerdict, Verdict
from conclave_env.env.actions import ACTION_SIZE
from conclave_env.env.observation import (
    OBS_BOUND,
    TRACK_FEATURES,
    _nearest,
    build_observations,
    observation_size,
)
from conclave_env.report import SensingReport, TrackSet

NAMES = ("cav_0", "cav_1", "cav_2", "cis_0")


def one_by_one(names, reports, verdict, progress, k, actions, agent_index):
    """The observation of each agent on its own, straight from the schema's table."""
    n_p = len(names)
    trust, alarm = np.zeros(n_p), np.zeros(n_p)
    if verdict is not None:
        for i, name in enumerate(names):
            v = verdict.participants[name]
            trust[i] = v.trust if np.isfinite(v.trust) else 0.0
            alarm[i] = float(v.flagged or v.status != "trusted")
    own = 5 + 2 * n_p
    fused_at = own + TRACK_FEATURES * k
    act = fused_at + TRACK_FEATURES * k
    out = {}
    for p, name in enumerate(names):
        obs = np.zeros(observation_size(n_p, k, agent_index))
        rep = reports.get(name)
        if rep is not None:
            origin = rep.pose[0:2]
            obs[0:2] = origin / 100.0
            obs[2] = rep.pose[2] / np.pi
            obs[3] = rep.speed / 20.0
            f = _nearest(rep.tracks.position, rep.tracks.velocity, origin, k)
            obs[own : own + f.size] = f.ravel()
            if verdict is not None and len(verdict.fused):
                f = _nearest(verdict.fused.position, verdict.fused.velocity, origin, k)
                obs[fused_at : fused_at + f.size] = f.ravel()
        obs[4] = progress
        obs[5 : 5 + n_p] = trust
        obs[5 + n_p : 5 + 2 * n_p] = alarm
        if actions is not None and name in actions:
            obs[act : act + ACTION_SIZE] = actions[name]
        if agent_index:
            obs[act + ACTION_SIZE + p] = 1.0
        out[name] = np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)
    return out


def random_round(rng, n_tracks, n_fused, missing):
    reports = {}
    for name, m in zip(NAMES, n_tracks, strict=True):
        if name in missing:
            continue
        pos = rng.normal(0, 60, (m, 2))
        if m > 2:
            pos[1] = pos[0]  # a tie in distance: the stable order decides
            pos[2] = np.nan if rng.random() < 0.5 else pos[2]  # NaN sorts last
        tracks = TrackSet(
            pos,
            np.tile(np.eye(2), (m, 1, 1)),
            rng.normal(0, 8, (m, 2)),
            np.ones((m, 2)),
            np.zeros(m),
            np.ones(m),
        )
        pose = np.array([*rng.normal(0, 120, 2), rng.uniform(-np.pi, np.pi)])
        reports[name] = SensingReport(
            name, 3, 3.0, pose, np.eye(2), float(rng.uniform(0, 15)), tracks
        )
    fused = FusedTracks(
        rng.normal(0, 60, (n_fused, 2)),
        np.tile(np.eye(2), (n_fused, 1, 1)),
        rng.normal(0, 8, (n_fused, 2)),
    )
    trusts = [0.3, float("nan"), 1.7, 0.9]
    verdict = Verdict(
        {
            n: ParticipantVerdict(t, flagged=(i == 2), status="rejected" if i == 3 else "trusted")
            for i, (n, t) in enumerate(zip(NAMES, trusts, strict=True))
        },
        fused,
    )
    return reports, verdict


@pytest.mark.parametrize(
    "n_tracks, n_fused, missing, k",
    [
        ((5, 0, 20, 3), 7, (), 4),  # more tracks than k, none, fewer than k
        ((1, 2, 3, 4), 0, ("cav_1",), 16),  # no fused tracks, an agent off the map
        ((0, 0, 0, 0), 30, ("cis_0", "cav_0"), 2),
        ((40, 40, 40, 40), 40, (), 16),  # values past the bound are clipped
    ],
)
@pytest.mark.parametrize("agent_index", [False, True])
def test_vectorized_observations_equal_agent_by_agent(n_tracks, n_fused, missing, k, agent_index):
    rng = np.random.default_rng(sum(n_tracks) + k)
    reports, verdict = random_round(rng, n_tracks, n_fused, missing)
    actions = {"cav_1": rng.uniform(-1, 1, ACTION_SIZE), "cis_0": np.zeros(ACTION_SIZE)}
    for v, acts in ((verdict, actions), (None, None)):
        got = build_observations(NAMES, reports, v, 0.25, k, actions=acts, agent_index=agent_index)
        want = one_by_one(NAMES, reports, v, 0.25, k, acts, agent_index)
        assert list(got) == list(want)
        for name in NAMES:
            assert got[name].dtype == np.float32
            assert got[name].tobytes() == want[name].tobytes(), name


def test_advance_is_step_with_observations_built_when_asked(small_bank):
    """``advance`` plays the same round as ``step``; ``observe()`` after it gives the very
    observations ``step`` returned, and warm-up rounds (built by nobody) change nothing."""
    import conclave_env

    def play(use_advance):
        env = conclave_env.parallel_env(
            defense="conclave", max_rounds=8, warmup_rounds=2, bank=small_bank
        )
        obs, _ = env.reset(seed=3)
        out = [obs]
        rng = np.random.default_rng(0)
        for r in range(6):
            acts = {"cav_1": rng.uniform(-1, 1, ACTION_SIZE).astype(np.float32)} if r % 2 else {}
            if use_advance:
                rewards, terms, truncs, infos = env.advance(acts)
                if r != 2:  # one round nobody observes
                    out.append(env.observe())
            else:
                obs, rewards, terms, truncs, infos = env.step(acts)
                if r != 2:
                    out.append(obs)
            out.append((rewards, terms, truncs, infos["cav_1"]["trust"]))
        out.append(env.state())
        return out

    stepped, advanced = play(False), play(True)
    assert len(stepped) == len(advanced)
    for a, b in zip(stepped, advanced, strict=True):
        if isinstance(a, dict):
            assert a.keys() == b.keys()
            for k in a:
                assert a[k].tobytes() == b[k].tobytes()
        elif isinstance(a, np.ndarray):
            assert a.tobytes() == b.tobytes()
        else:
            assert a == b
