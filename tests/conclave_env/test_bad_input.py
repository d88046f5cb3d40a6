"""Bad configuration and malformed actions get a clear, typed error naming the field."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import conclave_env
from conclave_env.config import LIDAR
from conclave_env.errors import ActionError, ConfigError


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_cavz": 3}, "n_cavz"),
        ({"n_cavs": -1}, "n_cavs"),
        ({"n_cis": -2}, "n_cis"),
        ({"n_cavs": 2.5}, "n_cavs"),
        ({"n_cavs": 0, "n_cis": 0}, "n_cavs"),
        ({"max_rounds": 0}, "max_rounds"),
        ({"scene": "movie"}, "scene"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"info_level": "strings"}, "info_level"),
        ({"max_rounds": 5, "max_cycles": 6}, "max_cycles"),
        ({"defense": "magic"}, "defense"),
        ({"preset": "tiny"}, "preset"),
        ({"frame_hz": 4}, "frame_hz"),
        ({"min_visibility": 1.5}, "min_visibility"),
        ({"cav_sensors": (dataclasses.replace(LIDAR, fov_deg=0.0),)}, "cav_sensors[0].fov_deg"),
        ({"cav_sensors": (dataclasses.replace(LIDAR, fov_deg=361.0),)}, "cav_sensors[0].fov_deg"),
        ({"cis_sensors": (dataclasses.replace(LIDAR, range_m=-5.0),)}, "cis_sensors[0].range_m"),
        ({"cav_sensors": (dataclasses.replace(LIDAR, kind="radar"),)}, "cav_sensors[0].kind"),
        ({"faults": ["E1"]}, "faults[0]"),
    ],
)
def test_bad_configuration_names_the_field(kwargs, field, small_bank):
    with pytest.raises(ConfigError) as err:
        conclave_env.parallel_env(bank=small_bank, **kwargs)
    assert err.value.field == field
    assert field in str(err.value)


def test_episode_longer_than_bank(small_bank):
    with pytest.raises(ConfigError, match="max_rounds"):
        conclave_env.parallel_env(bank=small_bank, max_rounds=10_000)


def test_fov_360_is_accepted(small_bank):
    env = conclave_env.parallel_env(
        bank=small_bank, max_rounds=2, cis_sensors=(dataclasses.replace(LIDAR, fov_deg=360.0),)
    )
    env.reset(seed=0)


@pytest.fixture
def env(small_bank):
    e = conclave_env.parallel_env(bank=small_bank, max_rounds=5)
    e.reset(seed=0)
    return e


@pytest.mark.parametrize(
    "action",
    [
        np.zeros(9),
        np.zeros((10, 1)),
        np.full(10, np.nan),
        np.array([0, 0, 0, np.inf, 0, 0, 0, 0, 0, 0]),
        "go",
    ],
)
def test_malformed_action(env, action):
    zeros = {a: np.zeros(10) for a in env.agents}
    zeros["cav_2"] = action
    with pytest.raises(ActionError) as err:
        env.step(zeros)
    assert err.value.agent == "cav_2"
    # nothing was consumed: the same round can still be stepped with a good action
    assert env.round == 0
    env.step({a: np.zeros(10) for a in env.agents})
    assert env.round == 1


def test_action_for_unknown_agent(env):
    with pytest.raises(ConfigError, match="actions"):
        env.step({"cav_9": np.zeros(10)})


def test_out_of_range_actions_are_clipped(small_bank):
    a = conclave_env.parallel_env(bank=small_bank, max_rounds=3, info_level="full")
    b = conclave_env.parallel_env(bank=small_bank, max_rounds=3, info_level="full")
    a.reset(seed=4)
    b.reset(seed=4)
    big = np.array([0, 0, 0, 0, 5.0, -7.0, 0, 0, 0, 0])
    unit = np.clip(big, -1, 1)
    ia = a.step({"cav_0": big})[4]
    ib = b.step({"cav_0": unit})[4]
    assert ia["cav_0"]["picture"] == ib["cav_0"]["picture"]


def test_zero_action_leaves_report_unchanged(env):
    before = env.unwrapped.pending_round.reports["cav_1"]
    env.step({a: np.zeros(10) for a in env.agents})
    record = env.unwrapped.last_round
    assert record.sensing.reports["cav_1"] is before
    assert record.sent["cav_1"] is before
