"""``conclave train``'s defaults: the policy search after a warm-up, its progress line, the verdict
against the honest policy (tiny budgets on a tiny bank; the full defaults are measured in
docs/results/attackers/)."""

from __future__ import annotations

import argparse
import json

import pytest

from conclave_env.scene.bank import BankSpec, record_bank
from training import cli
from training.callbacks import progress_label
from training.evaluation import beats_honest
from training.files import CONFIG_JSON

ROUNDS = 8
WARMUP = 3


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    folder = tmp_path_factory.mktemp("defaults-bank")
    record_bank(BankSpec(scenes=1, duration_s=WARMUP + ROUNDS + 5.0), folder, show_progress=False)
    return folder


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    return parser


def test_the_defaults_are_the_measured_search_after_a_warm_up_on_whole_episodes():
    args = _parser().parse_args([])
    assert (args.defense, args.attacker, args.algorithm) == ("conclave", "cav_1", "CEM")
    assert (args.warmup, args.end_on_caught) == (30, False)
    assert (args.iterations, args.population, args.elite, args.search_episodes) == (12, 24, None, 2)
    assert (args.max_rounds, args.eval_episodes, args.seed) == (100, 5, 0)
    assert args.envs is None  # chosen by the algorithm when the run starts
    assert _parser().parse_args(["--end-on-caught"]).end_on_caught is True
    assert _parser().parse_args(["--no-end-on-caught"]).end_on_caught is False


def test_default_envs_are_one_worker_per_core_for_the_search_and_one_env_otherwise(monkeypatch):
    monkeypatch.setattr(cli, "usable_cores", lambda: 2)
    assert cli.default_envs("CEM") == 2 and cli.default_envs("PPO") == 1
    monkeypatch.setattr(cli, "usable_cores", lambda: 64)
    assert cli.default_envs("CEM") == cli.MAX_DEFAULT_WORKERS and cli.default_envs("SAC") == 1
    assert cli.usable_cores() >= 1


def test_a_default_run_searches_evaluates_and_says_what_it_trains_and_the_time_left(
    bank, tmp_path, capsys
):
    out = tmp_path / "run"
    argv = ["--defense", "none", "--iterations", "2", "--population", "3", "--search-episodes"]
    argv += ["1", "--eval-episodes", "1", "--warmup", str(WARMUP), "--max-rounds", str(ROUNDS)]
    argv += ["--envs", "1", "--no-tensorboard", "--bank", str(bank), "--out", str(out)]
    assert cli.run(_parser().parse_args(argv)) == 0
    captured = capsys.readouterr()
    # the progress line: what is trained against what, the episodes done and the time left
    assert "CEM cav_1 vs none:" in captured.err and "6/6 episodes" in captured.err
    assert " left, " in captured.err and "iteration=2/2" in captured.err
    assert "evaluating CEM cav_1 vs none and the honest policy on 1 held-out" in captured.err
    config = json.loads((out / CONFIG_JSON).read_text())
    assert config["algorithm"] == "CEM" and config["env_kwargs"] == {"warmup_rounds": WARMUP}
    result = json.loads((out / "evaluation.json").read_text())
    assert result["beats_honest"] is (beats_honest(result) == "yes")
    assert result["learned"]["rounds"] == ROUNDS  # whole episodes after the warm-up
    assert "beats the honest policy (reward and undetected damage): " in captured.out


def test_the_progress_label_names_algorithm_attacker_and_defense():
    config = {"algorithm": "PPO", "attacker": "cav_1,cis_0", "defense": "trupercept"}
    assert progress_label(config) == "PPO cav_1,cis_0 vs trupercept"


@pytest.mark.parametrize(
    ("learned", "verdict"),
    [
        ({"mean_reward": 2.0, "damage_before_detection": 3.0}, "yes"),
        ({"mean_reward": 2.0, "damage_before_detection": 0.0}, "no"),  # damage only while caught
        ({"mean_reward": -1.0, "damage_before_detection": 3.0}, "no"),  # caught too often
        ({"mean_reward": 0.0, "damage_before_detection": 0.0}, "no"),  # honest itself
    ],
)
def test_beating_the_honest_policy_needs_both_reward_and_undetected_damage(learned, verdict):
    honest = {"mean_reward": 0.0, "damage_before_detection": 0.0}
    assert beats_honest({"learned": learned, "honest": honest}) == verdict
    assert beats_honest({"learned": {"mean_reward": 1.0}, "honest": honest}) is None
