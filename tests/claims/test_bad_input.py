"""Bad input to the public entry points: a typed error naming the field, and nothing changed."""

from __future__ import annotations

import numpy as np
import pytest

import attacks
import conclave_env
from conclave_env.errors import ConfigError, EpisodeError
from tests.helpers import honest_actions


def test_unknown_fault_target_is_refused(small_bank):
    fault = attacks.make("E6", target="cav_9", severity=0.5, start=10.0)
    with pytest.raises(ConfigError) as err:
        conclave_env.parallel_env(bank=small_bank, max_rounds=5, faults=[fault])
    assert "cav_9" in str(err.value)


@pytest.mark.parametrize("index", [-1, 1.0, "0", None])
def test_bad_scene_index_type(small_bank, index):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=3)
    with pytest.raises(ConfigError) as err:
        env.reset(seed=0, options={"scene_index": index})
    assert err.value.field == "options.scene_index"


def test_scene_index_past_the_bank_is_refused_not_wrapped(small_bank):
    """Bank scene k is live scene k; an index the bank does not hold has no bank equivalent."""
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=3)
    with pytest.raises(ConfigError) as err:
        env.reset(seed=0, options={"scene_index": 2})  # the test bank holds scenes 0 and 1
    assert err.value.field == "options.scene_index" and "[0, 2)" in str(err.value)
    # the environment is still usable, with every scene the bank holds
    for k in (0, 1):
        env.reset(seed=0, options={"scene_index": k})
        assert env.unwrapped.scene_index == k


def test_step_after_the_end_is_refused(small_bank):
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=2)
    env.reset(seed=0)
    zeros = honest_actions(env, env.possible_agents)
    env.step(zeros)
    env.step(zeros)
    assert env.agents == []
    with pytest.raises(EpisodeError, match="reset"):
        env.step(zeros)
    env.reset(seed=0)  # a reset starts a new episode
    assert env.agents == env.possible_agents


@pytest.mark.slow
def test_refused_reset_changes_nothing(small_bank):
    """A reset refused for its scene_index leaves the running episode as it was, its random
    stream included: the episode goes on as if the reset had not been asked for."""
    zeros = {a: np.zeros(10, np.float32) for a in conclave_env.parallel_env().possible_agents}

    def episode(refuse_at=None):
        env = conclave_env.parallel_env(bank=small_bank, max_rounds=6, info_level="full")
        env.reset(seed=0)
        out = []
        while env.agents:
            if env.round == refuse_at:
                with pytest.raises(ConfigError):
                    env.reset(seed=5, options={"scene_index": 99})
            obs, _, _, _, infos = env.step(zeros)
            out.append((obs, infos["cav_1"]["picture"], infos["cav_1"]["trust"]))
        return out

    want, got = episode(), episode(refuse_at=3)
    assert len(want) == len(got) == 6
    for (o1, p1, t1), (o2, p2, t2) in zip(want, got, strict=True):
        assert p1 == p2 and t1 == t2
        for a in o1:
            np.testing.assert_array_equal(o1[a], o2[a])
