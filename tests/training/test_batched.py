"""``--vec batched``: SB3 over one AttackerVectorEnv plays what a DummyVecEnv plays, and
training's torch threads (skipped without stable-baselines3)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402

from conclave_env.env.vector import AttackerVectorEnv  # noqa: E402
from conclave_env.errors import ConfigError  # noqa: E402
from training import train as train_module  # noqa: E402
from training.envs import gymnasium_vec_env  # noqa: E402
from training.threads import torch_threads_set  # noqa: E402
from training.train import _build_vec_env, train_attacker  # noqa: E402

ROUNDS = 4
TINY = {"n_steps": 16, "batch_size": 16, "n_epochs": 1}


def _play(vec_env, steps: int, seed: int = 0):
    """Observations, rewards, dones and infos of ``steps`` random vector steps (seeded)."""
    rng = np.random.default_rng(seed)
    out, infos = [vec_env.reset()], [list(vec_env.reset_infos)]
    for _ in range(steps):
        a = rng.uniform(-1, 1, (vec_env.num_envs, *vec_env.action_space.shape))
        vec_env.step_async(a.astype(np.float32))
        obs, rew, done, info = vec_env.step_wait()
        out += [obs, rew, done]
        infos.append(info)
        infos.append(list(vec_env.reset_infos))
    vec_env.close()
    return out, infos


def _tiny_train(bank, out, **kw):
    """A tiny PPO run on ROUNDS-round episodes, no evaluation and no TensorBoard."""
    args = dict(seed=0, out=out, bank=bank, max_rounds=ROUNDS, progress=False)
    args.update(algo_kwargs=TINY, eval_every=0, tensorboard=False, **kw)
    return train_attacker(**args)


def _plain(value):
    """An info value with Monitor's wall-clock time taken out (the only field that differs)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if k != "t"}
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    return (type(value).__name__, repr(value))


def test_batched_plays_what_dummy_plays(small_bank):
    steps = 3 * ROUNDS + 1  # three episode ends per game: the autoreset path runs
    dummy = _build_vec_env("conclave", ["cav_1"], small_bank, ROUNDS, {}, 2, "dummy", 7)
    batched = _build_vec_env("conclave", ["cav_1"], small_bank, ROUNDS, {}, 2, "batched", 7)
    assert isinstance(batched.vector_env, AttackerVectorEnv)
    a, ia = _play(dummy, steps)
    b, ib = _play(batched, steps)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)
    ends = 0
    for row_a, row_b in zip(ia, ib, strict=True):
        for d1, d2 in zip(row_a, row_b, strict=True):
            assert _plain(d1) == _plain(d2)
            ends += "terminal_observation" in d1
    assert ends == 2 * 3  # every game ended three times, each with its terminal observation
    assert all(
        "attack" in d and "episode" in d for row in ia for d in row if "terminal_observation" in d
    )


def test_batched_training_gives_the_dummy_model(small_bank, tmp_path):
    params = {}
    for vec in ("dummy", "batched"):
        path = _tiny_train(small_bank, tmp_path / vec, timesteps=32, n_envs=2, vec=vec)
        from stable_baselines3 import PPO

        params[vec] = PPO.load(path, device="cpu").policy.state_dict()
    assert params["dummy"].keys() == params["batched"].keys()
    for key, value in params["dummy"].items():
        assert torch.equal(value, params["batched"][key]), key


def test_the_adapter_refuses_next_step_autoreset(small_bank):
    vector = AttackerVectorEnv(1, bank=small_bank, max_rounds=ROUNDS, wrappers=(Monitor,))
    with pytest.raises(ConfigError, match="vector_env"):
        gymnasium_vec_env(vector)
    vector.close()


def test_training_runs_on_the_given_threads_and_restores_them(small_bank, tmp_path, monkeypatch):
    seen = []
    build = train_module._build_vec_env

    def spy(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return build(*args, **kwargs)

    monkeypatch.setattr(train_module, "_build_vec_env", spy)
    before = torch.get_num_threads()
    with torch_threads_set(2):
        _tiny_train(small_bank, tmp_path / "run", timesteps=16)
        assert seen == [1]  # training's default: one thread in this process
        assert torch.get_num_threads() == 2  # the caller's setting, restored
    assert torch.get_num_threads() == before
