"""RecurrentPPO attackers: a tiny run, its LSTM state kept within an episode and reset per
episode, evaluation and loading (skipped without sb3-contrib)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

from agents.learned import LearnedPolicy, sb3_class  # noqa: E402
from conclave_env.errors import ConfigError  # noqa: E402
from tests.helpers import attacker_episode_actions  # noqa: E402
from training import cli  # noqa: E402
from training.envs import make_colluding_game  # noqa: E402
from training.evaluation import play, play_colluding  # noqa: E402
from training.spec import TrainSpec  # noqa: E402
from training.train import (  # noqa: E402
    RECURRENT_BATCH,
    RECURRENT_LSTM_HIDDEN,
    TENSORBOARD_DIR,
    TRAINING_JSON,
    default_algo_kwargs,
    evaluate_attacker,
    make_attacker_env,
    train_attacker,
)

ROUNDS = 12
TINY = {"n_steps": 48, "batch_size": 24, "n_epochs": 1, "policy_kwargs": {"lstm_hidden_size": 8}}


@pytest.fixture(scope="module")
def bank(short_bank):
    return short_bank(25.0)  # the bank tests/training/test_train.py records


@pytest.fixture(scope="module")
def trained(bank, tmp_path_factory):
    return train_attacker(
        algorithm="RecurrentPPO",
        timesteps=96,
        seed=0,
        out=tmp_path_factory.mktemp("recurrent"),
        bank=bank,
        max_rounds=ROUNDS,
        progress=False,
        algo_kwargs=TINY,
        eval_every=48,
        eval_episodes=1,
    )


def _episode(policy, bank, seed: int = 3) -> np.ndarray:
    return attacker_episode_actions(policy, bank, ROUNDS, seed)


def test_a_tiny_run_saves_a_recurrent_model_with_its_algorithm(trained):
    out = trained.parent
    meta = json.loads((out / TRAINING_JSON).read_text())
    assert meta["config"]["algorithm"] == "RecurrentPPO"
    assert meta["config"]["versions"]["sb3_contrib"]
    assert meta["timesteps_done"] >= 96
    assert meta["evaluations"]  # the periodic evaluation played the recurrent policy
    assert (out / "best_model.zip").is_file()
    assert any((out / TENSORBOARD_DIR).rglob("events.out.tfevents*"))
    model = sb3_class("RecurrentPPO").load(trained, device="cpu")
    assert type(model.policy).__name__ == "RecurrentActorCriticPolicy"
    assert model.policy.lstm_actor.hidden_size == 8


def test_the_policy_carries_its_lstm_state_through_an_episode(trained, bank):
    policy = LearnedPolicy(trained, "RecurrentPPO")
    assert policy.recurrent
    played = _episode(policy, bank)
    # the same observations, each from a fresh state: not what the carried state gives
    fresh = LearnedPolicy(trained, "RecurrentPPO")
    env = make_attacker_env("conclave", "cav_1", bank, ROUNDS)
    obs, _ = env.reset(seed=3)
    stateless = []
    for a in played:
        fresh.reset()
        stateless.append(fresh(obs))
        obs, *_ = env.step(a)
    env.close()
    assert not np.allclose(played[1:], np.array(stateless)[1:])
    np.testing.assert_allclose(played[0], stateless[0])


def test_two_episodes_on_one_seed_give_the_same_actions_after_a_reset(trained, bank):
    policy = LearnedPolicy(trained, "RecurrentPPO")
    first = _episode(policy, bank)
    carried = _episode(policy, bank)  # no reset: the first episode's state goes on
    policy.reset()
    second = _episode(policy, bank)
    np.testing.assert_array_equal(first, second)
    assert not np.array_equal(first, carried)


class Recorded:
    """A policy's actions, recorded; ``reset`` reaches the policy."""

    def __init__(self, policy: LearnedPolicy) -> None:
        self.policy, self.actions = policy, []

    def reset(self) -> None:
        self.policy.reset()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self.actions.append(self.policy(obs))
        return self.actions[-1]


def test_play_resets_the_state_every_episode(trained, bank):
    policy = Recorded(LearnedPolicy(trained, "RecurrentPPO"))
    env = make_attacker_env("conclave", "cav_1", bank, ROUNDS)
    try:
        play(env, policy, 1, 5)
        play(env, policy, 1, 5)  # the same episode again, the policy not rebuilt
    finally:
        env.close()
    actions = np.array(policy.actions)
    np.testing.assert_array_equal(actions[:ROUNDS], actions[ROUNDS:])


def test_colluding_attackers_each_get_their_own_state(trained, bank):
    game = make_colluding_game("conclave", ("cav_1", "cis_0"), bank, ROUNDS)
    policy = LearnedPolicy(trained, "RecurrentPPO")
    calls = []
    original = LearnedPolicy.__call__

    def spy(self, obs):
        calls.append(id(self))
        return original(self, obs)

    try:
        LearnedPolicy.__call__ = spy
        stats = play_colluding(game, policy, 1, 0)
    finally:
        LearnedPolicy.__call__ = original
        game.close()
    assert stats["rounds"] == 2 * ROUNDS
    assert len(set(calls)) == 2  # one policy object (one LSTM state) per attacker


def test_fork_keeps_the_model_and_starts_a_fresh_state(trained):
    policy = LearnedPolicy(trained, "RecurrentPPO")
    obs = np.zeros(policy.model.observation_space.shape, dtype=np.float32)
    policy(obs)
    other = policy.fork()
    assert other.model is policy.model
    assert other._state is None and policy._state is not None


def test_evaluation_reads_the_algorithm_beside_the_model(trained, bank):
    result = evaluate_attacker(trained, bank=bank, max_rounds=ROUNDS, episodes=1, seed=2)
    assert result["algorithm"] == "RecurrentPPO"
    for name in ("learned", "stochastic", "honest"):
        assert result[name]["rounds"] == ROUNDS
    assert result["honest"]["mean_reward"] == 0.0


def test_defaults_roll_out_as_ppo_with_sequence_minibatches_and_a_small_lstm():
    kw = default_algo_kwargs("RecurrentPPO", 20_000, 1, None)
    assert kw["n_steps"] == 512
    assert kw["batch_size"] == RECURRENT_BATCH
    assert kw["policy_kwargs"] == {"log_std_init": -1.5, "lstm_hidden_size": RECURRENT_LSTM_HIDDEN}
    short = default_algo_kwargs("RecurrentPPO", 100, 1, {"policy_kwargs": {"lstm_hidden_size": 4}})
    assert short["n_steps"] == 100 and short["batch_size"] == 100
    assert short["policy_kwargs"]["lstm_hidden_size"] == 4


@pytest.mark.parametrize("name", ["RecurrentPPo", "LSTM", "", None])
def test_a_bad_algorithm_name_is_a_config_error_naming_the_field(name, trained):
    with pytest.raises(ConfigError) as exc:
        TrainSpec(algorithm=name)
    assert exc.value.field == "algorithm"
    with pytest.raises(ConfigError) as exc:
        LearnedPolicy(trained, name)
    assert exc.value.field == "algorithm"


def test_the_cli_accepts_recurrent_ppo(bank, tmp_path):
    import argparse

    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(
        ["--algorithm", "RecurrentPPO", "--bank", str(bank), "--out", str(tmp_path)]
    )
    args.envs = cli.default_envs(args.algorithm)
    assert args.envs == 1
    spec = cli.train_spec(args, "dummy")
    assert spec.algorithm == "RecurrentPPO"
    with pytest.raises(SystemExit):
        parser.parse_args(["--algorithm", "LSTM"])


def test_the_benchmark_spec_passes_the_rl_algorithm_on():
    from eval.benchmark import BenchmarkSpec

    assert BenchmarkSpec.create("quick").rl_algorithm == "PPO"
    spec = BenchmarkSpec.create("quick", rl_algorithm="RecurrentPPO")
    assert spec.to_json()["rl_algorithm"] == "RecurrentPPO"
    with pytest.raises(ConfigError) as exc:
        BenchmarkSpec.create("quick", rl_algorithm="SAC")
    assert exc.value.field == "rl_algorithm"


def test_the_benchmark_rl_job_trains_its_spec_algorithm(monkeypatch, tmp_path):
    import training
    from eval import benchmark

    seen = {}

    def fake_train(**kwargs):
        seen.update(kwargs)
        return tmp_path / "model.zip"

    monkeypatch.setattr(training, "train_attacker", fake_train)
    spec = benchmark.BenchmarkSpec.create(
        "quick", rl_algorithm="RecurrentPPO", rl_timesteps=64
    ).to_json()
    benchmark.rl_job(str(tmp_path), "none", "cav_1", spec, None)
    assert seen["algorithm"] == "RecurrentPPO" and seen["timesteps"] == 64
