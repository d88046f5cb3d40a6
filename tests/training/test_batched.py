"""``--vec batched``: SB3 over one AttackerVectorEnv plays what a DummyVecEnv plays, and
training's torch threads (skipped without stable-baselines3)."""

from __future__ import annotations

import gymnasium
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


def _mixed(rows) -> bool:
    """Whether some vector step's games disagree on the type of ``picture.rmse_m`` (None where
    the picture is empty, a float elsewhere): what Gymnasium's stacking would cast."""
    for row in rows:
        kinds = {type(d.get("picture", {}).get("rmse_m", 0.0)) for d in row}
        if len(kinds) > 1:
            return True
    return False


@pytest.mark.parametrize(
    "n_envs, game",
    [(2, {}), pytest.param(3, {"end_on_caught": True}, marks=pytest.mark.slow)],
    ids=["fixed-ends", "caught-ends"],
)
def test_batched_plays_what_dummy_plays(small_bank, n_envs, game):
    steps = 3 * ROUNDS + 1  # three episode ends per game: the autoreset path runs
    dummy = _build_vec_env("conclave", ["cav_1"], small_bank, ROUNDS, game, n_envs, "dummy", 7)
    batched = _build_vec_env("conclave", ["cav_1"], small_bank, ROUNDS, game, n_envs, "batched", 7)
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
    if not game:
        assert ends == 2 * 3  # every game ended three times, each with its terminal observation
    else:  # games caught early end at different steps, and their infos' types differ
        assert ends > n_envs * 3 and _mixed(ia)
    assert all(
        "attack" in d and "episode" in d for row in ia for d in row if "terminal_observation" in d
    )


@pytest.mark.slow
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


class _Toy(gymnasium.Env):
    """Two-step episodes whose infos hold an array, a "_"-key, a "final_"-key and a None."""

    observation_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(2, np.float32), {"is_final_round": False, "_private": 1}

    def step(self, action):
        self.k += 1
        info = {"vec": np.arange(3.0) + self.k, "_private": self.k, "rmse": None}
        return np.full(2, self.k / 4, np.float32), 0.5, self.k >= 2, False, info


def test_the_adapter_over_gymnasiums_own_sync_vector_env():
    vector = gymnasium.vector.SyncVectorEnv(
        [_Toy, _Toy], autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP
    )
    vec = gymnasium_vec_env(vector)
    vec.seed(0)
    vec.reset()
    assert vec.reset_infos == [{"is_final_round": False, "_private": 1}] * 2
    vec.step_async(np.zeros((2, 1), np.float32))
    _, rewards, dones, infos = vec.step_wait()
    assert rewards.dtype == np.float32 and not dones.any()
    for info in infos:
        np.testing.assert_array_equal(info["vec"], [1.0, 2.0, 3.0])
        assert info["_private"] == 1 and info["rmse"] is None
    vec.step_async(np.zeros((2, 1), np.float32))
    obs, _, dones, infos = vec.step_wait()
    assert dones.all() and not obs.any()  # the reset observations
    for info in infos:
        np.testing.assert_array_equal(info["terminal_observation"], [0.5, 0.5])
        assert info["_private"] == 2 and info["TimeLimit.truncated"] is False
    assert vec.reset_infos == [{"is_final_round": False, "_private": 1}] * 2
    vec.close()


def test_the_cli_evaluates_on_the_threads_it_trained_on(small_bank, tmp_path, monkeypatch):
    from conclave_cli import main
    from training import cli

    seen = []
    evaluate = cli._evaluate

    def spy(args, model, algorithm):
        seen.append(torch.get_num_threads())
        return evaluate(args, model, algorithm)

    monkeypatch.setattr(cli, "_evaluate", spy)
    argv = ["train", "--algorithm", "PPO", "--warmup", "0", "--timesteps", "8", "--max-rounds", "2"]
    argv += ["--bank", str(small_bank)]
    argv += ["--out", str(tmp_path / "run"), "--no-tensorboard", "--no-progress"]
    argv += ["--eval-episodes", "1", "--torch-threads", "1"]
    with torch_threads_set(2):
        assert main(argv) == 0
    assert seen == [1]
