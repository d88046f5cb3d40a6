"""Conventions of the ecosystem, tried as each client's user would: PettingZoo's own tests,
numeric fixed-shape infos, the global state, spaces, naming, Gymnasium ids, garbage collection
and TorchRL's wrapper."""

from __future__ import annotations

import functools
import gc
import types
import warnings
import weakref

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import max_cycles_test, render_test

import conclave_env
from conclave_env import conclave_v1
from conclave_env.defense.minimums import REASONS as MINIMUM_REASONS
from conclave_env.env.outcome import REASON_CODES, STATUS_CODES
from conclave_env.errors import ConfigError
from conclave_env.protocol import REASONS
from tests.helpers import honest_actions


def zeros(env) -> dict:
    return honest_actions(env)


def test_pettingzoo_max_cycles_test(small_bank):
    module = types.SimpleNamespace(
        parallel_env=functools.partial(conclave_v1.parallel_env, bank=small_bank),
        env=functools.partial(conclave_v1.env, bank=small_bank),
    )
    max_cycles_test(module)
    env = conclave_v1.parallel_env(bank=small_bank, max_cycles=3)
    assert env.max_rounds == 3


def test_pettingzoo_render_test(small_bank):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "human" without a display draws offscreen, warning so
        render_test(functools.partial(conclave_v1.env, bank=small_bank, max_rounds=10))


def test_render_before_reset_is_a_clear_error(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=3, render_mode="rgb_array")
    with pytest.raises(RuntimeError, match="reset"):
        env.render()


@pytest.mark.parametrize("level", ["full", "numeric"])
def test_infos_have_the_same_keys_at_reset_and_step(small_bank, level):
    env = conclave_env.parallel_env(
        defense="conclave", bank=small_bank, max_rounds=3, info_level=level
    )
    _, at_reset = env.reset(seed=0)
    _, _, _, _, at_step = env.step(zeros(env))
    for a in env.possible_agents:
        assert at_reset[a].keys() == at_step[a].keys()
        assert {"trust", "flagged", "status", "reason", "time"} <= at_step[a].keys()
        if level == "numeric":
            for key, value in at_step[a].items():
                first = np.asarray(at_reset[a][key])
                assert np.asarray(value).shape == first.shape, key
                assert np.asarray(value).dtype.kind in "biuf", key
    if level == "numeric":
        info = at_step["cav_0"]
        # no score yet: 0.0 flagged invalid (no NaN: the determinism checkers compare with ==)
        assert at_reset["cav_0"]["trust"] == 0.0 and not at_reset["cav_0"]["trust_valid"]
        assert all(np.isfinite(np.asarray(v)).all() for v in info.values())
        assert info["status"] in STATUS_CODES.values()
        assert info["truth_pose"].shape == (3,)


@pytest.mark.parametrize("level", ["full", "numeric"])
def test_pettingzoo_seed_test_passes(small_bank, level):
    """PettingZoo's determinism check compares infos with ==: no NaN may hide in them."""
    import functools

    from pettingzoo.test import parallel_seed_test

    parallel_seed_test(
        functools.partial(
            conclave_env.parallel_env,
            defense="conclave",
            bank=small_bank,
            max_rounds=6,
            info_level=level,
        )
    )


def test_numeric_codes_follow_the_verdict(small_bank):
    import attacks

    fault = attacks.make("E11", target="cav_2", severity=1.0, start=0.0)
    env = conclave_env.parallel_env(
        defense="conclave", bank=small_bank, max_rounds=3, faults=[fault], info_level="numeric"
    )
    env.reset(seed=0)
    _, _, _, _, infos = env.step(zeros(env))
    verdict = env.unwrapped.last_round.verdict.participants
    assert verdict["cav_2"].status == "rejected"
    for a, v in verdict.items():
        assert infos[a]["status"] == STATUS_CODES[v.status]
        assert infos[a]["reason"] == REASON_CODES[v.reason]
    assert infos["cav_2"]["truth_faulty"] and not infos["cav_0"]["truth_faulty"]
    assert set(REASONS) <= set(REASON_CODES)  # every protocol reason has its own code
    assert set(MINIMUM_REASONS.values()) <= set(REASON_CODES)  # and every minimums reason
    assert len(set(REASON_CODES.values())) == len(REASON_CODES)


def test_state_for_centralized_critics(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=3)
    with pytest.raises(RuntimeError, match="reset"):
        env.state()
    obs, _ = env.reset(seed=0)
    assert env.state() in env.state_space
    obs, *_ = env.step(zeros(env))
    state = env.state()
    assert state in env.state_space
    assert np.array_equal(state, np.concatenate([obs[a] for a in env.possible_agents]))


def test_spaces_are_dicts_and_unknown_agents_are_refused(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=3)
    assert env.observation_spaces.keys() == set(env.possible_agents)
    assert env.action_space("cav_0") is env.action_spaces["cav_0"]
    assert env.observation_space("cis_1") is env.observation_space("cis_1")
    with pytest.raises(ConfigError, match="cav_9"):
        env.observation_space("cav_9")
    with pytest.raises(ConfigError, match="cav_9"):
        env.action_space("cav_9")


def test_closed_environments_are_garbage_collected(small_bank):
    refs = []
    for _ in range(3):
        env = conclave_env.parallel_env(bank=small_bank, max_rounds=3)
        env.observation_space("cav_0")
        env.action_space("cav_0")
        env.reset(seed=0)
        env.step(zeros(env))
        env.close()
        refs.append(weakref.ref(env))
        del env
    gc.collect()
    assert all(r() is None for r in refs)


def test_conclave_v1_module(small_bank):
    par = conclave_v1.parallel_env(bank=small_bank, max_rounds=3)
    assert par.metadata["name"] == "conclave_v1" == conclave_v1.__name__.rsplit(".", 1)[1]
    raw = conclave_v1.raw_env(bank=small_bank, max_rounds=3)
    aec = conclave_v1.env(bank=small_bank, max_rounds=3)
    assert raw.unwrapped is not aec.unwrapped
    assert type(aec.unwrapped) is type(raw.unwrapped)
    aec.reset(seed=0)
    assert aec.agent_selection == "cav_0"


@pytest.mark.parametrize(
    "env_id", ["conclave/Attacker-v1", "Attacker-v1", "conclave_env:Attacker-v1"]
)
def test_gymnasium_ids(small_bank, env_id):
    conclave_env.register_envs()  # idempotent: a second registration changes nothing
    env = gymnasium.make(env_id, attacker="cav_1", bank=small_bank, max_rounds=3)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    env.close()


def test_torchrl_pettingzoo_wrapper(small_bank):
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    torch.set_num_threads(1)
    env = conclave_env.parallel_env(
        defense="conclave", bank=small_bank, max_rounds=5, info_level="numeric"
    )
    wrapped = PettingZooWrapper(env=env, return_state=True, use_mask=False, seed=0)
    check_env_specs(wrapped, seed=0)
    rollout = wrapped.rollout(3)
    assert rollout["state"].shape == (3, *env.state_space.shape)
    assert rollout["cav", "info", "trust"].shape == (3, 4)
    wrapped.close()
