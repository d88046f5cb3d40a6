"""The reward-weight curriculum: its syntax, that the weights reach every kind of VecEnv during
training, and a run of a few steps (skipped without stable-baselines3)."""

from __future__ import annotations

import argparse
import functools
import json

import numpy as np
import pytest

from conclave_env.env.outcome import RewardWeights
from conclave_env.errors import ConfigError
from training.curriculum import Curriculum

ROUNDS = 20


def test_parse_and_linear_ramp():
    c = Curriculum.parse("penalty:0.1->1.0@0.5, ghost:0.5->0.25")
    assert c.spec() == "caught:0.1->1@0.5,ghost:0.5->0.25@0.75"
    assert c.weights(0.0) == RewardWeights(caught=0.1, ghost=0.5)
    assert c.weights(0.25).caught == pytest.approx(0.55)
    assert c.weights(0.5).caught == pytest.approx(1.0) and c.weights(1.0).caught == 1.0
    assert c.weights(0.375).ghost == pytest.approx(0.375)
    # the fields without a ramp keep the base weights
    assert c.weights(0.3).position == RewardWeights().position
    assert Curriculum.parse("caught:0->1", {"position": 0.3}).weights(0.9).position == 0.3


@pytest.mark.parametrize(
    "text",
    ["", "caught", "caught:0.1", "caught:0.1-1.0", "speed:0->1", "caught:-1->1",
     "caught:0->1@1.5", "caught:0->1,penalty:0->1", "caught:0->1;ghost:0->1"],
)  # fmt: skip
def test_bad_curricula_name_the_field(text):
    with pytest.raises(ConfigError) as err:
        Curriculum.parse(text)
    assert err.value.field == "curriculum"


sb3 = pytest.importorskip("stable_baselines3")
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor  # noqa: E402

from training import cli  # noqa: E402
from training.curriculum import curriculum_callback  # noqa: E402
from training.envs import collusion_vec_env, make_attacker_env, make_colluding_game  # noqa: E402
from training.train import CONFIG_JSON, TRAINING_JSON, train_attacker  # noqa: E402

REPLAY = np.zeros(10, dtype=np.float32)
REPLAY[9] = 1.0  # replaying a peer's report: CONClave flags it from the second round on


@pytest.fixture(scope="module")
def bank(short_bank):
    return short_bank(ROUNDS + 5.0)


def _vec_env(kind: str, bank):
    if kind == "collusion":
        game = functools.partial(
            make_colluding_game, "conclave", ("cav_1", "cis_0"), str(bank), ROUNDS, {}
        )
        return VecMonitor(collusion_vec_env([game, game]))
    factory = functools.partial(make_attacker_env, "conclave", "cav_1", str(bank), ROUNDS, {})
    cls = SubprocVecEnv if kind == "subproc" else DummyVecEnv
    return make_vec_env(factory, n_envs=2, seed=0, vec_env_cls=cls)


@pytest.mark.parametrize(
    "kind", ["dummy", pytest.param("subproc", marks=pytest.mark.slow), "collusion"]
)
def test_the_weight_reaches_the_reward_of_every_env(kind, bank):
    venv = _vec_env(kind, bank)
    try:
        assert all(w["caught"] == 1.0 for w in venv.env_method("set_reward_weights"))
        set_to = venv.env_method("set_reward_weights", {"caught": 0.25})
        assert len(set_to) == venv.num_envs and all(w["caught"] == 0.25 for w in set_to)
        venv.reset()
        actions = np.stack([REPLAY] * venv.num_envs)
        penalties = set()
        for _ in range(4):
            _, rewards, _, infos = venv.step(actions)
            for r, info in zip(rewards, infos, strict=True):
                if info["reward_penalty"]:
                    penalties.add(info["reward_penalty"])
                    # the reward the learner sees carries the scheduled penalty
                    assert r == pytest.approx(info["reward_damage"] - 0.25, abs=1e-5)
        assert penalties == {0.25}
    finally:
        venv.close()


@pytest.mark.parametrize("kind", ["dummy", "collusion"])
def test_the_callback_moves_the_weights_during_learning(kind, bank):
    venv = _vec_env(kind, bank)
    record: dict = {}
    try:
        model = sb3.PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=0)
        callback = curriculum_callback(Curriculum.parse("caught:0.2->0.6@1.0"), 96, record)
        model.learn(total_timesteps=64, callback=callback)
        steps = record["curriculum_steps"]
        assert steps[0] == {"timesteps": 0, **RewardWeights(caught=0.2).__dict__}
        # one change per rollout, rising linearly with the timesteps done
        assert [s["timesteps"] for s in steps] == list(range(0, 64, 16 * venv.num_envs))
        assert [s["caught"] for s in steps] == pytest.approx(
            [0.2 + 0.4 * s["timesteps"] / 96 for s in steps], abs=1e-4
        )
        now = venv.env_method("set_reward_weights")
        assert all(w == {k: v for k, v in steps[-1].items() if k != "timesteps"} for w in now)
    finally:
        venv.close()


@pytest.mark.slow
def test_cli_passes_the_curriculum(bank, tmp_path, capsys):
    out = tmp_path / "run"
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(
        ["--algorithm", "PPO", "--warmup", "0", "--timesteps", "64", "--out", str(out),
         "--bank", str(bank), "--max-rounds", str(ROUNDS), "--eval-episodes", "1",
         "--no-progress", "--no-tensorboard", "--curriculum", "penalty:0.3->1.0@0.5"]
    )  # fmt: skip
    assert cli.run(args) == 0
    meta = json.loads((out / TRAINING_JSON).read_text())
    assert meta["config"]["curriculum"] == "caught:0.3->1@0.5"
    assert meta["config"]["curriculum_timesteps"] == 64
    assert json.loads((out / CONFIG_JSON).read_text()) == meta["config"]
    assert meta["curriculum_steps"][0] == {"timesteps": 0, **RewardWeights(caught=0.3).__dict__}
    assert (out / "evaluation.json").is_file() and "learned" in capsys.readouterr().out


@pytest.mark.slow
def test_training_rewards_carry_the_scheduled_penalty(bank, tmp_path):
    # a wide policy is caught often; with the penalty scheduled at 0 the episodes it was
    # caught in earn their damage only (weight 1 would take 1 per caught round)
    train_attacker(
        timesteps=80, seed=0, out=tmp_path / "w", bank=bank, max_rounds=ROUNDS,
        progress=False, eval_every=0, tensorboard=False, curriculum="caught:0->0@0",
        algo_kwargs={"n_steps": 40, "batch_size": 40, "n_epochs": 1,
                     "policy_kwargs": {"log_std_init": 1.0}},
    )  # fmt: skip
    episodes = json.loads((tmp_path / "w" / TRAINING_JSON).read_text())["episodes"]
    assert len(episodes) == 4 and sum(e["caught_fraction"] for e in episodes) > 0
    for e in episodes:
        assert e["reward"] == pytest.approx(e["length"] * e["mean_damage"], abs=1e-3)


@pytest.mark.slow
def test_resume_continues_the_schedule(bank, tmp_path):
    kw = dict(
        seed=0, out=tmp_path / "r", bank=bank, max_rounds=ROUNDS, progress=False,
        algo_kwargs={"n_steps": 32, "batch_size": 32, "n_epochs": 1}, eval_every=0,
        tensorboard=False, curriculum="caught:0.0->1.0@1.0", curriculum_timesteps=128,
    )  # fmt: skip
    train_attacker(timesteps=64, **kw)
    train_attacker(timesteps=64, resume=True, **kw)
    steps = json.loads((tmp_path / "r" / TRAINING_JSON).read_text())["curriculum_steps"]
    assert [s["timesteps"] for s in steps] == [0, 32, 64, 96]
    assert [s["caught"] for s in steps] == [0.0, 0.25, 0.5, 0.75]


def test_train_refuses_a_bad_curriculum(bank, tmp_path):
    with pytest.raises(ConfigError) as err:
        train_attacker(timesteps=8, out=tmp_path / "x", bank=bank, curriculum="caught:1->0@2")
    assert err.value.field == "curriculum"
    assert not (tmp_path / "x").exists()
