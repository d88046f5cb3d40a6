"""The batched Attacker-v1 (conclave_env/env/vector.py): gymnasium.make_vec, same as one by one."""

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
        "conclave_env:Attacker-v1", num_envs=3, bank=small_bank, max_rounds=20
    )
    assert isinstance(envs.unwrapped, AttackerVectorEnv)
    assert envs.num_envs == 3
    banks = {id(e.unwrapped.game.scene.bank) for e in envs.unwrapped.envs}
    assert len(banks) == 1  # one scene bank shared by every game
    obs, infos = envs.reset(seed=0)
    assert obs.shape == (3, *envs.single_observation_space.shape)
    assert infos["_trust"].all()
    envs.close()


def _same(got, want) -> bool:
    """Exactly equal, dtype included (NaN equal to NaN where the values are floats)."""
    got, want = np.asarray(got), np.asarray(want)
    if got.dtype != want.dtype or got.shape != want.shape:
        return False
    return bool(np.array_equal(got, want, equal_nan=want.dtype.kind in "fc"))


def _check_info(batched: dict, i: int, info: dict, where: tuple) -> None:
    """Game ``i``'s part of Gymnasium's dict-of-arrays infos (a ``_key`` mask per key, nested
    dicts as nested dicts, arrays whole in object arrays) is exactly its own ``info`` dict."""
    for key, value in info.items():
        assert batched[f"_{key}"][i], (*where, key)
        if isinstance(value, dict):
            _check_info(batched[key], i, value, (*where, key))
        else:
            assert _same(batched[key][i], value), (*where, key, batched[key][i], value)
    marked = {k for k in batched if not k.startswith("_") and batched[f"_{k}"][i]}
    assert marked == set(info), (*where, marked ^ set(info))


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_batched_equals_one_by_one(small_bank, mode):
    """Observations, rewards, flags and infos of game i equal AttackerEnv seeded seed + i,
    stepped alone, through an episode end (max_rounds) and the autoreset that follows."""
    n, seed = 2, 11
    envs = gymnasium.make_vec(
        "conclave_env:Attacker-v1",
        num_envs=n,
        bank=small_bank,
        max_rounds=ROUNDS,
        defense="conclave",
        autoreset_mode=mode,
    )
    assert isinstance(envs.unwrapped, AttackerVectorEnv)
    rng = np.random.default_rng(0)
    steps = [_actions(envs.single_action_space, rng, n) for _ in range(ROUNDS + 2)]
    obs, infos = envs.reset(seed=seed)
    got = [obs.copy()]
    got_infos = [infos]
    rewards, dones = [], []
    for a in steps:
        obs, r, term, trunc, infos = envs.step(a)
        got.append(obs.copy())
        got_infos.append(infos)
        rewards.append(r.copy())
        dones.append(term | trunc)
    envs.close()
    # the episode ends (max_rounds) with steps left to play after it: the autoreset is tested
    ends = [k for k, d in enumerate(dones) if d.any()]
    assert ends and ends[0] < len(steps) - 1 and all(dones[ends[0]])
    for i in range(n):
        env = AttackerEnv(bank=small_bank, max_rounds=ROUNDS, defense="conclave")
        o, info = env.reset(seed=seed + i)
        assert np.array_equal(o, got[0][i])
        _check_info(got_infos[0], i, info, (i, "reset"))
        pending_reset = False
        for k, a in enumerate(steps):
            if mode == "NextStep" and pending_reset:
                o, info = env.reset()
                r, done = 0.0, False
                pending_reset = False
            else:
                o, r, term, trunc, info = env.step(a[i])
                done = term or trunc
                if done:
                    if mode == "SameStep":
                        final = {"final_obs": o, "final_info": info}
                        o, info = env.reset()
                        info = {**info, **final}
                    else:
                        pending_reset = True
            assert np.array_equal(o, got[k + 1][i]), (i, k)
            assert r == rewards[k][i] and done == dones[k][i], (i, k)
            _check_info(got_infos[k + 1], i, info, (i, k))
        env.close()


def test_bad_arguments_are_named(small_bank):
    with pytest.raises(ConfigError, match="num_envs"):
        AttackerVectorEnv(num_envs=0, bank=small_bank, max_rounds=20)
    with pytest.raises(ConfigError, match="autoreset_mode"):
        AttackerVectorEnv(num_envs=1, bank=small_bank, max_rounds=20, autoreset_mode="Disabled")
