"""Training learned attackers: tiny runs on a tiny bank (skipped without stable-baselines3)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402

from agents.learned import LearnedPolicy  # noqa: E402
from conclave_env.errors import ConfigError  # noqa: E402
from tests.helpers import attacker_episode_actions  # noqa: E402
from training import cli  # noqa: E402
from training.train import (  # noqa: E402
    BEST_MODEL_FILE,
    CONFIG_JSON,
    MODEL_FILE,
    REWARD_PLOT,
    TENSORBOARD_DIR,
    TRAINING_JSON,
    evaluate_attacker,
    make_attacker_env,
    train_attacker,
)

ROUNDS = 20
TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 2}


@pytest.fixture(scope="module")
def bank(short_bank):
    return short_bank(ROUNDS + 5.0)


def _train(bank, out, **kw):
    args = dict(
        timesteps=64,
        seed=0,
        out=out,
        bank=bank,
        max_rounds=ROUNDS,
        progress=False,
        algo_kwargs=TINY,
        eval_every=0,
    )
    args.update(kw)
    return train_attacker(**args)


def _first_episode_actions(model_path, bank, seed=3):
    return attacker_episode_actions(LearnedPolicy(model_path, "PPO"), bank, ROUNDS, seed)


@pytest.fixture(scope="module")
def trained(bank, tmp_path_factory):
    before = torch.get_num_threads()
    torch.set_num_threads(3)  # a caller's own setting: training runs on 1, then restores it
    try:
        path = _train(bank, tmp_path_factory.mktemp("run-a"))
        assert torch.get_num_threads() == 3
    finally:
        torch.set_num_threads(before)
    return path


def test_tiny_run_saves_a_loadable_model(trained, bank):
    out = trained.parent
    assert trained == out / MODEL_FILE and trained.is_file()
    assert (out / REWARD_PLOT).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    meta = json.loads((out / TRAINING_JSON).read_text())
    assert meta["status"] == "done" and meta["timesteps_done"] == 64
    assert meta["config"]["algorithm"] == "PPO" and meta["config"]["max_rounds"] == ROUNDS
    assert len(meta["episodes"]) == 64 // ROUNDS
    assert all(
        np.isfinite(e["reward"]) and 0 <= e["caught_fraction"] <= 1 for e in meta["episodes"]
    )
    assert meta["checkpoints"] and all((out / c["path"]).is_file() for c in meta["checkpoints"])
    assert json.loads((out / CONFIG_JSON).read_text()) == meta["config"]
    assert meta["config"]["torch_threads"] == 1
    assert list((out / TENSORBOARD_DIR).rglob("events.out.tfevents.*"))
    assert not list(out.rglob("*.tmp"))  # atomic writes leave no temporaries
    actions = _first_episode_actions(trained, bank)
    assert actions.shape == (ROUNDS, 10) and actions.dtype == np.float32
    assert np.all(np.abs(actions) <= 1.0)


def test_evaluate_reports_learned_and_honest(trained, bank):
    r = evaluate_attacker(
        trained, "conclave", "cav_1", episodes=1, seed=5, bank=bank, max_rounds=ROUNDS
    )
    for name in ("learned", "honest"):
        s = r[name]
        assert s["rounds"] == ROUNDS and 0 <= s["caught_fraction"] <= 1
        assert np.isfinite(s["mean_reward"])
    assert r["honest"]["caught_fraction"] == 0.0  # an honest participant is not caught here
    assert r["honest"]["mean_reward"] == 0.0 and r["honest"]["mean_damage"] == 0.0
    assert r["stochastic"]["rounds"] == ROUNDS  # the sampled policy plays the same episodes
    assert r["advantage"] == pytest.approx(r["learned"]["mean_reward"] - r["honest"]["mean_reward"])


def test_same_seed_same_actions(trained, bank, tmp_path):
    again = _train(bank, tmp_path / "run-b")
    first = json.loads((trained.parent / TRAINING_JSON).read_text())["episodes"]
    second = json.loads((again.parent / TRAINING_JSON).read_text())["episodes"]
    assert [e["reward"] for e in first] == [e["reward"] for e in second]
    np.testing.assert_array_equal(
        _first_episode_actions(trained, bank), _first_episode_actions(again, bank)
    )


@pytest.mark.slow
def test_subproc_workers_register_the_env(bank, tmp_path):
    sub = _train(bank, tmp_path / "sub", n_envs=2, vec="subproc")
    dummy = _train(bank, tmp_path / "dummy", n_envs=2, vec="dummy")
    s = json.loads((sub.parent / TRAINING_JSON).read_text())
    d = json.loads((dummy.parent / TRAINING_JSON).read_text())
    assert s["timesteps_done"] == 64 and len(s["episodes"]) == 2  # one per worker
    # workers seeded seed + rank: the same run in workers or in this process
    assert [e["reward"] for e in s["episodes"]] == [e["reward"] for e in d["episodes"]]
    assert LearnedPolicy(sub)(
        np.zeros(
            make_attacker_env("conclave", "cav_1", bank, ROUNDS).observation_space.shape,
            dtype=np.float32,
        )
    ).shape == (10,)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"algorithm": "DQN"}, "algorithm"),
        ({"timesteps": 0}, "timesteps"),
        ({"timesteps": 2.5}, "timesteps"),
        ({"attacker": "cav_9"}, "attacker"),
        ({"n_envs": 0}, "n_envs"),
        ({"vec": "ray"}, "vec"),
        ({"defense": "fortress"}, "defense"),
        ({"max_rounds": 10_000}, "max_rounds"),
        ({"attacker": "cav_1,cav_1"}, "attacker"),
        ({"attacker": "cav_1,cis_9"}, "attacker"),
        ({"eval_every": -1}, "eval_every"),
    ],
)
def test_bad_input_raises_config_error(bank, tmp_path, kwargs, field):
    out = tmp_path / "never"
    with pytest.raises(ConfigError) as info:
        _train(bank, out, **kwargs)
    assert info.value.field == field
    assert not out.exists()  # nothing written before the check


def test_cli_parser_and_bad_run(bank, tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="conclave")
    sub = parser.add_subparsers(dest="command")
    cli.add_parser(sub)
    argv = ["train", "--algorithm", "PPO", "--attacker", "cav_7", "--timesteps", "8"]
    argv += ["--out", str(tmp_path / "x"), "--warmup", "0"]
    args = parser.parse_args([*argv, "--bank", str(bank), "--max-rounds", "20"])
    assert args.command == "train" and args.algorithm == "PPO" and args.envs is None
    assert cli.run(args) == 2 and args.envs == 1  # a stable-baselines3 run: one env
    assert "attacker" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--timesteps", "0"])


def test_periodic_evaluation_keeps_the_best_model(bank, tmp_path):
    out = tmp_path / "best"
    _train(bank, out, eval_every=32, eval_episodes=1)
    meta = json.loads((out / TRAINING_JSON).read_text())
    assert [e["timesteps"] for e in meta["evaluations"]] == [32, 64]
    best = max(meta["evaluations"], key=lambda e: e["mean_reward"])
    assert meta["best"]["mean_reward"] == best["mean_reward"]
    assert (out / BEST_MODEL_FILE).is_file() and (out / CONFIG_JSON).is_file()


def _colluding(bank, out):
    return _train(bank, out, attacker="cav_1,cis_0", timesteps=64, n_envs=1)


def test_colluding_attackers_share_one_policy_deterministically(bank, tmp_path):
    a = _colluding(bank, tmp_path / "c1")
    b = _colluding(bank, tmp_path / "c2")
    ma = json.loads((a.parent / TRAINING_JSON).read_text())
    mb = json.loads((b.parent / TRAINING_JSON).read_text())
    assert ma["config"]["attackers"] == ["cav_1", "cis_0"] and ma["config"]["vec_slots"] == 2
    # 2 slots x 32 steps: each attacker finishes one episode of 20 rounds
    assert ma["timesteps_done"] == 64 and len(ma["episodes"]) == 2
    assert [e["reward"] for e in ma["episodes"]] == [e["reward"] for e in mb["episodes"]]
    r = evaluate_attacker(
        a, "none", "cav_1,cis_0", episodes=1, seed=2, bank=bank, max_rounds=ROUNDS
    )
    assert r["attacker"] == "cav_1,cis_0" and r["learned"]["rounds"] == 2 * ROUNDS
    assert r["honest"]["mean_reward"] == 0.0


@pytest.mark.slow
def test_ppo_learns_to_beat_honest_against_no_defense(small_bank, tmp_path):
    """Against defense none (nothing is caught), PPO's sampled policy does damage within a few
    thousand steps: its held-out episode reward beats the honest policy's exact 0, and the
    training curve rises."""
    model = train_attacker(
        defense="none",
        attacker="cav_1",
        timesteps=3000,
        seed=0,
        out=tmp_path / "learn",
        bank=small_bank,
        max_rounds=50,
        progress=False,
        eval_every=0,
        tensorboard=False,
        algo_kwargs={"n_steps": 256, "batch_size": 64},
    )
    meta = json.loads((model.parent / TRAINING_JSON).read_text())
    rewards = [e["reward"] for e in meta["episodes"]]
    third = len(rewards) // 3
    assert np.mean(rewards[-third:]) > np.mean(rewards[:third]) + 1.0
    r = evaluate_attacker(
        model, "none", "cav_1", episodes=2, seed=500, bank=small_bank, max_rounds=50
    )
    assert r["honest"]["mean_reward"] == 0.0
    assert r["stochastic"]["mean_reward"] > 1.0 and r["stochastic"]["mean_damage"] > 0


def test_sac_defaults_start_narrow_with_a_small_entropy_coefficient(bank):
    """SAC's defaults: gSDE and the automatic entropy coefficient from 0.01 reach the model
    (SB3's "auto" starts at 1); a user's value wins."""
    from stable_baselines3 import SAC

    from training.envs import make_attacker_env
    from training.train import SAC_ENT_COEF, default_algo_kwargs

    kwargs = default_algo_kwargs("SAC", 1000, 1, None)
    assert kwargs["use_sde"] is True and kwargs["ent_coef"] == SAC_ENT_COEF == "auto_0.01"
    assert default_algo_kwargs("SAC", 1000, 1, {"ent_coef": 0.2})["ent_coef"] == 0.2
    assert "ent_coef" not in default_algo_kwargs("PPO", 1000, 1, None)
    env = make_attacker_env("none", "cav_1", str(bank), 20, {})
    model = SAC("MlpPolicy", env, seed=0, **kwargs)
    assert float(torch.exp(model.log_ent_coef).item()) == pytest.approx(0.01)
    env.close()


def test_episode_tally_counts_damage_before_the_first_caught_round():
    from training.envs import EpisodeTally

    tally = EpisodeTally()
    for damage, status in [
        (1.0, "trusted"),
        (2.0, "trusted"),
        (4.0, "distrusted"),
        (8.0, "trusted"),
    ]:
        tally.add({"reward_damage": damage, "status": status, "flagged": False})
    s = tally.summary()
    assert s["damage_before_detection"] == 3.0 and s["mean_damage"] == 15.0 / 4
    assert s["caught_fraction"] == 0.25


@pytest.mark.slow
def test_cli_trains_with_a_warmup_and_episodes_ending_when_caught(bank, tmp_path, capsys):
    out = tmp_path / "game"
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(
        ["--algorithm", "PPO", "--timesteps", "64", "--out", str(out), "--bank", str(bank),
         "--max-rounds", str(ROUNDS), "--eval-episodes", "1", "--no-progress",
         "--no-tensorboard", "--warmup", "3", "--end-on-caught"]
    )  # fmt: skip
    assert cli.run(args) == 0
    meta = json.loads((out / TRAINING_JSON).read_text())
    assert meta["config"]["env_kwargs"] == {"warmup_rounds": 3, "end_on_caught": True}
    assert all(e["length"] <= ROUNDS for e in meta["episodes"])
    # an episode shorter than max_rounds ended at its first caught round
    assert all(e["caught_fraction"] > 0 for e in meta["episodes"] if e["length"] < ROUNDS)
    result = json.loads((out / "evaluation.json").read_text())
    assert result["honest"]["damage_before_detection"] == 0.0
    assert result["learned"]["rounds"] == ROUNDS  # the final evaluation plays whole episodes
    assert "undetected" in capsys.readouterr().out


@pytest.mark.slow
def test_cli_resume_continues_the_saved_run(bank, tmp_path, capsys):
    out = tmp_path / "resumed"
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    argv = ["--algorithm", "PPO", "--warmup", "0", "--timesteps", "64", "--out", str(out),
            "--bank", str(bank), "--max-rounds", str(ROUNDS), "--eval-episodes", "1",
            "--no-progress", "--no-tensorboard"]  # fmt: skip
    assert cli.run(parser.parse_args(argv)) == 0
    first = json.loads((out / TRAINING_JSON).read_text())
    assert cli.run(parser.parse_args([*argv, "--resume"])) == 0
    again = json.loads((out / TRAINING_JSON).read_text())
    assert again["timesteps_done"] > first["timesteps_done"]
    assert again["episodes"][: len(first["episodes"])] == first["episodes"]
    assert len(again["episodes"]) > len(first["episodes"])
    separate = parser.parse_args([*argv, "--resume", "--policies", "separate"])
    assert cli.run(separate) == 2 and "resume" in capsys.readouterr().err
