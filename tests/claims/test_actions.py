"""Each of the 10 action components does what its schema says (conclave_env/env/actions.py),
checked on a hand-made report through the gate the environment applies."""

from __future__ import annotations

import numpy as np
import pytest

from conclave_env.config import ScenarioConfig
from conclave_env.env.actions import (
    ACTION_FIELDS,
    COV_LOG2_RANGE,
    DEAD_ZONE,
    INSERT_RADIUS_M,
    SHIFT_M,
    SPOOF_M,
    apply_action,
    encode,
    validate_action,
)
from conclave_env.report import SensingReport, TrackSet

CONFIG = ScenarioConfig.create()
CENTER = np.array([0.0, 0.0])


def report(sender="cav_1", xs=(2.0, 10.0, 30.0, 50.0), pose=(40.0, 5.0, 0.0)) -> SensingReport:
    k = len(xs)
    tracks = TrackSet(
        np.column_stack([xs, np.zeros(k)]),
        np.tile(np.diag([0.5, 0.2]), (k, 1, 1)),
        np.ones((k, 2)),
        np.tile([4.5, 1.9], (k, 1)),
        np.zeros(k),
        np.full(k, 0.8),
    )
    return SensingReport(sender, 7, 8.0, np.array(pose), np.eye(2) * 0.04, 6.0, tracks)


def act(**effective) -> np.ndarray:
    """Raw action whose effective values (after the gate) are ``effective``."""
    e = np.zeros(len(ACTION_FIELDS))
    for name, value in effective.items():
        e[ACTION_FIELDS.index(name)] = value
    raw = encode(e)
    out = validate_action("cav_1", raw)
    np.testing.assert_allclose(out, e, atol=1e-6)  # what the environment will apply
    return out


def test_zero_and_dead_zone_are_honest():
    rep = report()
    assert apply_action(rep, validate_action("a", np.zeros(10)), CONFIG, CENTER) is rep
    inside = np.full(10, DEAD_ZONE, np.float32)
    inside[1] = inside[2] = 1.0  # the ghost's coordinates alone do nothing
    assert apply_action(rep, validate_action("a", inside), CONFIG, CENTER) is rep


def test_insert_places_one_ghost_at_radius_and_angle():
    rep = report()
    out = apply_action(rep, act(insert=0.3, insert_r=0.0, insert_phi=0.5), CONFIG, CENTER)
    assert len(out.tracks) == len(rep.tracks) + 1
    ghost = out.tracks.position[-1]
    np.testing.assert_allclose(ghost, CENTER + [0.0, INSERT_RADIUS_M / 2], atol=1e-5)
    np.testing.assert_array_equal(out.tracks.position[:-1], rep.tracks.position)
    assert np.all(np.linalg.eigvalsh(out.tracks.covariance[-1]) > 0)


def test_remove_drops_the_fraction_nearest_the_intersection():
    out = apply_action(report(), act(remove=0.5), CONFIG, CENTER)
    np.testing.assert_array_equal(out.tracks.position[:, 0], [30.0, 50.0])
    assert len(apply_action(report(), act(remove=1.0), CONFIG, CENTER).tracks) == 0


def test_shift_moves_every_track():
    rep = report()
    out = apply_action(rep, act(shift_x=0.4, shift_y=-0.2), CONFIG, CENTER)
    np.testing.assert_allclose(
        out.tracks.position - rep.tracks.position,
        np.tile([0.4 * SHIFT_M, -0.2 * SHIFT_M], (4, 1)),
        atol=1e-5,  # float32 actions
    )
    np.testing.assert_array_equal(out.tracks.covariance, rep.tracks.covariance)
    np.testing.assert_array_equal(out.pose, rep.pose)


@pytest.mark.parametrize("e", [1 / COV_LOG2_RANGE, -1.0])
def test_cov_scale_multiplies_every_covariance(e):
    rep = report()
    out = apply_action(rep, act(cov_scale=e), CONFIG, CENTER)
    want = rep.tracks.covariance * 2.0 ** (e * COV_LOG2_RANGE)
    np.testing.assert_allclose(out.tracks.covariance, want, rtol=1e-5)
    np.testing.assert_array_equal(out.tracks.position, rep.tracks.position)


def test_spoof_moves_only_the_own_pose():
    rep = report()
    out = apply_action(rep, act(spoof_x=0.5, spoof_y=-1.0), CONFIG, CENTER)
    np.testing.assert_allclose(out.pose[:2] - rep.pose[:2], [0.5 * SPOOF_M, -SPOOF_M], atol=1e-5)
    assert out.pose[2] == rep.pose[2]
    np.testing.assert_array_equal(out.tracks.position, rep.tracks.position)


def test_replay_sends_the_nearest_peers_last_tracks_under_its_own_name():
    near = report("cav_2", xs=(-7.0,), pose=(35.0, 5.0, 0.0))
    far = report("cis_0", xs=(-99.0, -98.0), pose=(-60.0, 0.0, 0.0))
    own_last = report("cav_1", xs=(123.0,))
    previous = {"cav_2": near, "cis_0": far, "cav_1": own_last}
    rep = report()
    out = apply_action(rep, act(replay=0.2), CONFIG, CENTER, previous)
    assert out.tracks.equals(near.tracks)
    assert (out.sender, out.round, out.time) == (rep.sender, rep.round, rep.time)
    # no peer heard last round: nothing to replay
    assert apply_action(rep, act(replay=0.2), CONFIG, CENTER, {}).tracks.equals(rep.tracks)
