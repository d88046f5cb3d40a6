"""Policy search for attackers (training/search.py, agents/linear.py): tiny runs on a tiny bank."""

from __future__ import annotations

import argparse
import importlib.util
import json

import numpy as np
import pytest

from agents.learned import LearnedPolicy
from agents.linear import PROGRESS_INDEX, LinearAttack
from conclave_env.env.actions import ACTION_SIZE, gate
from conclave_env.errors import ConfigError
from eval.attack import players, run_attack
from training import cli, search
from training.evaluation import evaluate_attacker
from training.files import CONFIG_JSON, REWARD_PLOT, TENSORBOARD_DIR, TRAINING_JSON
from training.search import BEST_MODEL_JSON, MODEL_JSON, play_candidate, search_attacker

ROUNDS = 12


@pytest.fixture(scope="module")
def bank(short_bank):
    return short_bank(ROUNDS + 10.0)


def _search(bank, out, **kw):
    args = dict(
        defense="none",
        attacker="cav_1",
        iterations=2,
        population=6,
        episodes=1,
        seed=0,
        out=out,
        bank=bank,
        max_rounds=ROUNDS,
        progress=False,
    )
    args.update(kw)
    return search_attacker(**args)


@pytest.fixture(scope="module")
def searched(bank, tmp_path_factory):
    return _search(bank, tmp_path_factory.mktemp("cem-a"))


def test_linear_attack_acts_base_plus_ramp_times_progress_and_round_trips():
    rng = np.random.default_rng(0)
    vector = rng.uniform(-1, 1, 2 * 2 * ACTION_SIZE)
    attack = LinearAttack.from_vector(("cav_1", "cis_0"), vector)
    assert np.array_equal(attack.vector(), vector)
    obs = np.zeros(40, np.float32)
    obs[PROGRESS_INDEX] = 0.5
    want = np.clip(attack.base[1] + 0.5 * attack.ramp[1], -1, 1).astype(np.float32)
    assert np.array_equal(attack.policy("cis_0")(obs), want)
    again = LinearAttack.from_json(json.loads(json.dumps(attack.to_json())))
    assert np.array_equal(again.vector(), vector) and again.attackers == attack.attackers
    honest = LinearAttack.from_vector(("cav_1",), np.zeros(2 * ACTION_SIZE))
    assert not gate(honest.policy("cav_1")(obs)).any()  # zeros: the honest action


@pytest.mark.parametrize(
    "data, field",
    [
        ({"fields": ["x"], "attackers": {}}, "model"),
        ({"fields": None}, "model"),
        (
            {"fields": LinearAttack.from_vector(("a",), np.zeros(20)).to_json()["fields"]},
            "model.attackers",
        ),
    ],
)
def test_bad_model_json_raises_config_error(data, field):
    with pytest.raises(ConfigError) as info:
        LinearAttack.from_json(data)
    assert info.value.field == field


def test_wrong_shape_or_nan_parameters_raise_config_error():
    with pytest.raises(ConfigError) as info:
        LinearAttack(("cav_1",), np.zeros((1, 3)), np.zeros((1, ACTION_SIZE)))
    assert info.value.field == "base"
    with pytest.raises(ConfigError) as info:
        LinearAttack(("cav_1",), np.zeros((1, ACTION_SIZE)), np.full((1, ACTION_SIZE), np.nan))
    assert info.value.field == "ramp"


def test_search_writes_its_files_and_finds_damage_against_no_defense(searched):
    out = searched.parent
    for name in (MODEL_JSON, BEST_MODEL_JSON, TRAINING_JSON, CONFIG_JSON, REWARD_PLOT):
        assert (out / name).is_file(), name
    meta = json.loads((out / TRAINING_JSON).read_text())
    assert meta["config"]["algorithm"] == "CEM" and len(meta["iterations"]) == 2
    first, last = meta["iterations"]
    assert first["mean_policy_score"] == 0.0  # the search starts at the honest policy
    # the population explores attacks; against no defense some of them do damage, and the
    # mean moves to the elite's: the second iteration's mean scores above honest
    assert first["elite_score"] > 0.0 and last["mean_policy_score"] > 0.0
    assert meta["best"]["iteration"] == 1
    logs = list((out / TENSORBOARD_DIR).glob("events.out.tfevents.*"))
    if importlib.util.find_spec("tensorboard") is not None:
        assert logs and logs[0].stat().st_size > 0  # the same scalars for TensorBoard


@pytest.mark.slow
def test_the_searched_policy_plays_in_evaluation_and_attack_discovery(searched, bank, tmp_path):
    result = evaluate_attacker(
        searched, defense="none", attacker="cav_1", episodes=1, bank=bank, max_rounds=ROUNDS
    )
    assert result["algorithm"] == "CEM" and "stochastic" not in result  # deterministic
    assert result["honest"]["mean_reward"] == 0.0
    assert result["learned"]["mean_reward"] > 0.0
    roster = players("cav_1", faults=["E14"], models=[searched])
    learned = [p for p in roster if p.kind == "learned"]
    assert [p.algorithm for p in learned] == ["CEM"]  # one player: no sampled variant
    summary = run_attack(
        tmp_path / "attack",
        defenses=("none",),
        faults=["E6"],
        rounds=ROUNDS - 2,
        models=[searched],
        bank=bank,
        progress=False,
    )
    row = summary["defenses"]["none"][learned[0].name]
    assert row["mean_damage"] > 0.0  # the searched attack damages the undefended picture


def test_a_model_json_alone_is_read_as_a_linear_attack(searched, bank, tmp_path):
    alone = tmp_path / "alone" / "attack.json"  # no training.json beside it
    alone.parent.mkdir()
    alone.write_text(searched.read_text())
    result = evaluate_attacker(alone, defense="none", episodes=1, bank=bank, max_rounds=ROUNDS)
    assert result["algorithm"] == "CEM" and result["learned"]["mean_reward"] > 0.0
    (learned,) = [p for p in players("cis_0", ["E6"], models=[alone]) if p.kind == "learned"]
    assert learned.targets == ("cav_1",) and learned.algorithm == "CEM"


@pytest.mark.slow
def test_same_seed_same_search_with_one_worker_or_two(bank, tmp_path, searched):
    twin = _search(bank, tmp_path / "two", workers=2)
    assert twin.read_text() == searched.read_text()
    other = _search(bank, tmp_path / "other", seed=1)
    assert other.read_text() != searched.read_text()


@pytest.mark.slow
def test_colluding_attackers_get_their_own_parameters(bank, tmp_path):
    model = _search(bank, tmp_path / "pair", attacker="cav_1,cis_0", iterations=2)
    attack = LinearAttack.load(model)
    assert attack.attackers == ("cav_1", "cis_0")
    assert not np.array_equal(attack.base[0], attack.base[1])  # drawn apart, kept apart
    obs = np.zeros(40, np.float32)
    obs[PROGRESS_INDEX] = 0.25
    for name in attack.attackers:  # each attacker's policy plays its own parameters
        assert np.array_equal(
            LearnedPolicy(model, "CEM", attacker=name)(obs), attack.raw(name, 0.25)
        )
    with pytest.raises(ConfigError) as info:
        LearnedPolicy(model, "CEM")  # two attackers: the policy must name one
    assert info.value.field == "attacker"
    result = evaluate_attacker(
        model, defense="none", attacker="cav_1,cis_0", episodes=1, bank=bank, max_rounds=ROUNDS
    )
    assert result["learned"]["rounds"] == 2 * ROUNDS


def test_a_candidate_episode_is_a_pure_function_of_candidate_and_seed(bank):
    """The process's cached game, reused after other candidates and seeds, plays an episode
    as a fresh game does (the search's results do not depend on which worker played what)."""
    vector = np.zeros(2 * ACTION_SIZE)
    vector[7] = 0.8  # spoof_x past the gate, constant
    other = np.zeros(2 * ACTION_SIZE)
    other[[3, 4, 19]] = 0.9, -0.7, 0.6  # removal, a shift, a replay that ramps in
    env = (("warmup_rounds", 3),)
    task = ("conclave", ("cav_1",), vector, 5, str(bank), ROUNDS, env)
    fresh = play_candidate(task)
    search._close_games()
    first = play_candidate(task)
    play_candidate(("conclave", ("cav_1",), other, 6, str(bank), ROUNDS, env))
    again = play_candidate(task)
    assert fresh == first == again and first["rounds"] == ROUNDS
    honest = play_candidate(("conclave", ("cav_1",), np.zeros(20), 5, str(bank), ROUNDS, env))
    assert honest["return"] == 0.0 and first["return"] != 0.0
    search._close_games()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"population": 1}, "population"),
        ({"elite": 6}, "elite"),
        ({"iterations": 0}, "iterations"),
        ({"init_std": 0.0}, "init_std"),
        ({"init_std": float("nan")}, "init_std"),
        ({"noise": -0.1}, "noise"),
        ({"attacker": "cav_9"}, "attacker"),
        ({"seed": -1}, "seed"),
        ({"iterations": 5001, "episodes": 2}, "episodes"),
        ({"warmup_rounds": -1}, "warmup_rounds"),
        ({"end_on_caught": "yes"}, "end_on_caught"),
    ],
)
def test_bad_input_raises_config_error_before_writing(bank, tmp_path, kwargs, field):
    out = tmp_path / "never"
    with pytest.raises(ConfigError) as info:
        _search(bank, out, **kwargs)
    assert info.value.field == field
    assert not out.exists()


def test_cli_runs_the_search_and_refuses_what_does_not_apply(bank, tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="conclave")
    cli.add_parser(parser.add_subparsers(dest="command"))
    out = tmp_path / "cli"
    argv = ["train", "--algorithm", "CEM", "--defense", "none", "--iterations", "1"]
    argv += ["--population", "4", "--search-episodes", "1", "--eval-episodes", "1", "--warmup", "0"]
    argv += ["--bank", str(bank), "--max-rounds", str(ROUNDS), "--no-progress", "--out", str(out)]
    assert cli.run(parser.parse_args(argv)) == 0
    printed = capsys.readouterr().out
    assert "CEM attacker cav_1 vs none" in printed and "searched 1 iterations" in printed
    assert (out / "evaluation.json").is_file()
    assert cli.run(parser.parse_args([*argv, "--elite", "4"])) == 2
    assert "elite" in capsys.readouterr().err
    assert cli.run(parser.parse_args([*argv, "--resume"])) == 2
    assert cli.run(parser.parse_args([*argv, "--policies", "separate"])) == 2
    assert "policies: not with --algorithm CEM" in capsys.readouterr().err


def test_a_missing_bank_fails_before_anything_is_written(tmp_path):
    from conclave_env.errors import ConclaveError

    out = tmp_path / "never"
    with pytest.raises(ConclaveError):
        _search(tmp_path / "no-bank", out)
    assert not out.exists()


def test_reward_weights_as_a_mapping_and_the_default_elite_of_a_small_population(bank, tmp_path):
    model = _search(
        bank, tmp_path / "w", population=2, iterations=1, reward_weights={"caught": 0.5}
    )
    config = json.loads((model.parent / CONFIG_JSON).read_text())
    assert config["elite"] == 1 and config["env_kwargs"]["reward_weights"] == {"caught": 0.5}


@pytest.mark.slow
def test_a_campaign_plays_a_searched_attacker(searched, small_bank, tmp_path):
    from eval.campaign import run_campaign
    from eval.spec import LEARNED, CampaignSpec
    from eval.store import load_rows

    alone = tmp_path / "alone.json"
    alone.write_text(searched.read_text())
    spec = CampaignSpec.create(
        "quick",
        faults=["E2"],
        defenses=["conclave"],
        runs=1,
        severities={"E2": [5.0]},
        start_range=(40, 45),
        attacker=str(alone),  # a .json model: its algorithm is CEM, no training.json beside it
    )
    run_campaign(spec, tmp_path / "c", workers=1, bank=small_bank, progress=False)
    learned = [r for r in load_rows(tmp_path / "c") if r["fault"] == LEARNED]
    assert len(learned) == 1 and learned[0]["defense"] == "conclave"


def test_a_campaign_refuses_a_model_of_several_attackers(bank, tmp_path):
    from eval.spec import CampaignSpec

    pair = LinearAttack.from_vector(("cav_1", "cis_0"), np.zeros(4 * ACTION_SIZE))
    path = tmp_path / "pair.json"
    path.write_text(json.dumps(pair.to_json()))
    with pytest.raises(ConfigError) as info:
        CampaignSpec.create("quick", faults=["E2"], attacker=str(path))
    assert info.value.field == "attacker"


def test_an_episode_from_a_kept_start_is_the_episode_a_reset_plays(bank):
    """``play_colluding`` with ``starts`` resets each seed once and plays it again from a copy
    of that start (warm-up, defense state and random stream included): the same statistics."""
    from training.envs import make_colluding_game
    from training.evaluation import play_colluding

    vector = np.zeros(2 * ACTION_SIZE)  # base, then ramp
    vector[[3, 7]] = 0.9, 0.8  # removal and a spoof past the gate: the defense acts on them
    attack = LinearAttack.from_vector(("cav_1",), vector)
    policy = {"cav_1": attack.policy("cav_1")}
    game = make_colluding_game("conclave", ("cav_1",), str(bank), ROUNDS, {"warmup_rounds": 3})
    plain = [play_colluding(game, policy, 1, s) for s in (5, 6)]
    resets = []
    reset = game.reset

    def counted(**kw):
        resets.append(kw["seed"])
        return reset(**kw)

    game.reset = counted
    from conclave_env.env.starts import EpisodeStarts

    starts = EpisodeStarts()
    kept = [play_colluding(game, policy, 1, s, starts) for s in (5, 6, 5, 6, 5)]
    assert resets == [5, 6]
    assert kept == [plain[0], plain[1], plain[0], plain[1], plain[0]]
    assert plain[0] != plain[1] and plain[0]["mean_damage"] > 0
    game.close()
