"""Training learned attackers: tiny runs on a tiny bank (skipped without stable-baselines3)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.learned import LearnedPolicy  # noqa: E402
from conclave_env.errors import ConfigError  # noqa: E402
from conclave_env.scene.bank import BankSpec, record_bank  # noqa: E402
from training import cli  # noqa: E402
from training.train import (  # noqa: E402
    MODEL_FILE,
    REWARD_PLOT,
    TRAINING_JSON,
    evaluate_attacker,
    make_attacker_env,
    train_attacker,
)

ROUNDS = 20
TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 2}


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    folder = tmp_path_factory.mktemp("train-bank")
    record_bank(BankSpec(scenes=1, duration_s=ROUNDS + 5.0), folder, show_progress=False)
    return folder


def _train(bank, out, **kw):
    args = dict(
        timesteps=64,
        seed=0,
        out=out,
        bank=bank,
        max_rounds=ROUNDS,
        progress=False,
        algo_kwargs=TINY,
    )
    args.update(kw)
    return train_attacker(**args)


def _first_episode_actions(model_path, bank, seed=3):
    policy = LearnedPolicy(model_path, "PPO")
    env = make_attacker_env("conclave", "cav_1", bank, ROUNDS)
    obs, _ = env.reset(seed=seed)
    actions, done = [], False
    while not done:
        a = policy(obs)
        actions.append(a)
        obs, _, term, trunc, _ = env.step(a)
        done = term or trunc
    env.close()
    return np.array(actions)


@pytest.fixture(scope="module")
def trained(bank, tmp_path_factory):
    return _train(bank, tmp_path_factory.mktemp("run-a"))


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
    assert r["advantage"] == pytest.approx(r["learned"]["mean_reward"] - r["honest"]["mean_reward"])


def test_same_seed_same_actions(trained, bank, tmp_path):
    again = _train(bank, tmp_path / "run-b")
    first = json.loads((trained.parent / TRAINING_JSON).read_text())["episodes"]
    second = json.loads((again.parent / TRAINING_JSON).read_text())["episodes"]
    assert [e["reward"] for e in first] == [e["reward"] for e in second]
    np.testing.assert_array_equal(
        _first_episode_actions(trained, bank), _first_episode_actions(again, bank)
    )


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
    argv = ["train", "--attacker", "cav_7", "--timesteps", "8", "--out", str(tmp_path / "x")]
    args = parser.parse_args([*argv, "--bank", str(bank), "--max-rounds", "20"])
    assert args.command == "train" and args.algorithm == "PPO" and args.envs == 1
    assert cli.run(args) == 2
    assert "attacker" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--timesteps", "0"])
