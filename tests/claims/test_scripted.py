"""The scripted attackers (agents/scripted.py) do, through the action schema, what their fault
says: E5 removes, E6 inserts with its probability near the centre, E13 replays, E14 spoofs;
each registered for its fault with what the fault's N means for it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

import conclave_env
from agents.scripted import (
    SCRIPTED,
    ReplayAttacker,
    ScriptedAttacker,
    SpoofAttacker,
    make_scripted,
)
from attacks.perception import SPOOF_OFFSET_M
from conclave_env.env.actions import (
    ACTION_FIELDS,
    INSERT_RADIUS_M,
    SPOOF_M,
    encode,
    validate_action,
)
from conclave_env.errors import ConfigError
from tests.helpers import honest_actions

IDX = {n: i for i, n in enumerate(ACTION_FIELDS)}
OBS = np.zeros(8, np.float32)


def effective(policy, rounds=1):
    return np.array([validate_action("cav_1", policy(OBS)) for _ in range(rounds)])


def test_e5_removes_its_share_every_round():
    e = effective(make_scripted("E5", 0.4), 20)
    np.testing.assert_allclose(e[:, IDX["remove"]], 0.4, atol=1e-6)
    assert not np.delete(e, IDX["remove"], axis=1).any()  # nothing else


def test_e6_inserts_with_its_probability_within_8_m_of_the_centre():
    e = effective(make_scripted("E6", 0.3, seed=4), 1000)
    inserted = e[:, IDX["insert"]] > 0
    assert 0.25 < inserted.mean() < 0.35  # binomial(1000, 0.3): 5 sigma is 0.072
    radius = (e[inserted, IDX["insert_r"]] + 1) / 2 * INSERT_RADIUS_M
    assert radius.max() <= 8.0 + 1e-6
    assert not e[~inserted].any()  # honest in the other rounds
    # seeded: the same seed, the same rounds
    np.testing.assert_array_equal(e, effective(make_scripted("E6", 0.3, seed=4), 1000))


def test_e13_replays_every_round():
    e = effective(make_scripted("E13", 3), 10)
    assert (e[:, IDX["replay"]] > 0).all()


def spoof_offsets(policy, rounds=10) -> np.ndarray:
    e = effective(policy, rounds)
    return e[:, [IDX["spoof_x"], IDX["spoof_y"]]] * SPOOF_M


def test_e14_n_counts_spoofers_each_one_lane_width_off_in_a_fixed_direction():
    for n in (1, 2, 4):  # N is how many spoof, not how far: each is the same
        offsets = spoof_offsets(make_scripted("E14", n, seed=2))
        np.testing.assert_allclose(np.hypot(*offsets.T), SPOOF_OFFSET_M, rtol=1e-5)
        assert np.ptp(offsets, axis=0).max() < 1e-6  # the same direction every round
    assert SpoofAttacker.severity_is_count and ReplayAttacker.severity_is_count
    with pytest.raises(ConfigError, match="attacker"):
        make_scripted("E2", 1.0)


def test_e14_metres_option_spoofs_by_n_metres():
    offsets = spoof_offsets(make_scripted("E14", 5.0, seed=2, n="metres"))
    np.testing.assert_allclose(np.hypot(*offsets.T), 5.0, rtol=1e-5)
    with pytest.raises(ConfigError, match="severity"):
        make_scripted("E14", 20.0, n="metres")


def test_a_plugin_scripted_attacker_registers_with_a_class_keyword():
    @dataclass
    class Honk(ScriptedAttacker, fault_id="X9"):
        severity_is_count: ClassVar[bool] = True
        count_severity: ClassVar[float] = 0.25

        def __call__(self, observation):
            a = self._zeros()
            a[IDX["remove"]] = self.severity
            return encode(a)

    try:
        assert SCRIPTED["X9"] is Honk and "X9" in list(SCRIPTED)
        policy = make_scripted("X9", 3, seed=1)  # N = 3 attackers, each at its count severity
        assert isinstance(policy, Honk) and policy.severity == 0.25
        np.testing.assert_allclose(effective(policy, 3)[:, IDX["remove"]], 0.25, atol=1e-6)
        with pytest.raises(ConfigError, match="attacker"):

            class Mute(ScriptedAttacker, fault_id="X8"):  # no action: refused
                pass
    finally:
        SCRIPTED.unregister("X9")
    assert "X9" not in SCRIPTED and "X8" not in SCRIPTED


def test_e14_in_the_environment_moves_the_sent_pose(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=3)
    env.reset(seed=0)
    attacker = make_scripted("E14", 5.0, seed=1, n="metres")
    for _ in range(3):
        actions = honest_actions(env)
        actions["cav_1"] = attacker(OBS)  # it acts blind: the observation is not read
        env.step(actions)
        rec = env.unwrapped.last_round
        sent, sensed = rec.sent["cav_1"].pose, rec.sensing.reports["cav_1"].pose
        assert np.hypot(*(sent[:2] - sensed[:2])) == pytest.approx(5.0, rel=1e-5)
        assert np.array_equal(rec.sent["cav_0"].pose, rec.sensing.reports["cav_0"].pose)
