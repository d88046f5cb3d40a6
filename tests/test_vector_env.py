"""The batched Attacker-v0 (conclave_env/env/vector.py): gymnasium.make_vec, same as one by one."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import conclave_env  # noqa: F401  (registers the ids)
from conclave_env.env.attacker import AttackerEnv
from conclave_env.env.vector import AttackerVectorEnv
from conclave_env.errors import ConfigError

ROUNDS = 6


def _actions(space, rng, n):
    return rng.uniform(space.low, space.high, size=(n, *space.shape)).astype(np.float32)


def test_make_vec_uses_the_batched_env(small_bank):
    envs = gymnasium.make_vec(
        "conclave_env:Attacker-v0", num_envs=3, bank=small_bank, max_rounds=20
    )
    assert isinstance(envs.unwrapped, AttackerVectorEnv)
    assert envs.num_envs == 3
    banks = {id(e.unwrapped.game.scene.bank) for e in envs.unwrapped.envs}
    assert len(banks) == 1  # one scene bank shared by every game
    obs, infos = envs.reset(seed=0)
    assert obs.shape == (3, *envs.single_observation_space.shape)
    assert infos["_trust"].all()
    envs.close()


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_batched_equals_one_by_one(small_bank, mode):
    """Observations, rewards and flags of game i equal AttackerEnv seeded seed + i, stepped alone,
    through an episode end (max_rounds) and the autoreset that follows."""
    n, seed = 2, 11
    envs = AttackerVectorEnv(
        num_envs=n, bank=small_bank, max_rounds=ROUNDS, defense="conclave", autoreset_mode=mode
    )
    rng = np.random.default_rng(0)
    acts = _actions(envs.single_action_space, rng, n)
    steps = [_actions(envs.single_action_space, rng, n) for _ in range(ROUNDS + 2)]
    obs, _ = envs.reset(seed=seed)
    got = [obs.copy()]
    rewards, dones = [], []
    for a in steps:
        obs, r, term, trunc, _ = envs.step(a)
        got.append(obs.copy())
        rewards.append(r.copy())
        dones.append(term | trunc)
    envs.close()
    for i in range(n):
        env = AttackerEnv(bank=small_bank, max_rounds=ROUNDS, defense="conclave")
        o, _ = env.reset(seed=seed + i)
        assert np.array_equal(o, got[0][i])
        pending_reset = False
        for k, a in enumerate(steps):
            if mode == "NextStep" and pending_reset:
                o, _ = env.reset()
                r, done = 0.0, False
                pending_reset = False
            else:
                o, r, term, trunc, _ = env.step(a[i])
                done = term or trunc
                if done:
                    if mode == "SameStep":
                        o, _ = env.reset()
                    else:
                        pending_reset = True
            assert np.array_equal(o, got[k + 1][i]), (i, k)
            assert r == rewards[k][i] and done == dones[k][i], (i, k)
        env.close()
    assert acts.shape == (n, *envs.single_action_space.shape)


def test_bad_arguments_are_named(small_bank):
    with pytest.raises(ConfigError, match="num_envs"):
        AttackerVectorEnv(num_envs=0, bank=small_bank, max_rounds=20)
    with pytest.raises(ConfigError, match="autoreset_mode"):
        AttackerVectorEnv(num_envs=1, bank=small_bank, max_rounds=20, autoreset_mode="Disabled")
