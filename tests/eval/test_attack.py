"""``conclave attack``: attack discovery over defenses and players on shared seeds."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from conclave_env.errors import ConfigError
from eval.attack import pareto_front, players, run_attack

ROUNDS = 8


def test_pareto_front_keeps_only_unbeaten_points():
    pts = [(0.0, 0.0), (0.0, 1.0), (0.5, 2.0), (0.5, 1.5), (1.0, 2.0), (1.0, 3.0)]
    assert pareto_front(pts) == [1, 2, 5]


def test_roster_covers_honest_random_faults_and_scripted():
    names = [p.name for p in players("cav_1", ["E1", "E6", "E13"], n_steps=2)]
    assert names[:2] == ["honest", "random"]
    assert {"E1@1", "E1@10", "E6@0.1", "E6@1", "E13@1"} <= set(names)
    assert {"scripted-E6@0.1", "scripted-E6@1", "scripted-E13@1"} <= set(names)
    with pytest.raises(ConfigError) as info:
        players("cav_1", ["E99"])
    assert info.value.field == "faults"


@pytest.fixture(scope="module")
def model(small_bank, tmp_path_factory):
    pytest.importorskip("stable_baselines3")
    from training.train import train_attacker

    out = tmp_path_factory.mktemp("attack-model")
    return train_attacker(
        defense="none",
        attacker="cav_1",
        timesteps=32,
        bank=small_bank,
        max_rounds=ROUNDS,
        out=out,
        progress=False,
        eval_every=0,
        tensorboard=False,
        algo_kwargs={"n_steps": 32, "batch_size": 32, "n_epochs": 1},
    )


def test_attack_run_writes_report_and_honest_scores_zero(small_bank, tmp_path, model):
    out = tmp_path / "attack"
    out.mkdir()
    stale = out / "actions_a-player-of-an-older-report.png"
    stale.write_bytes(b"an older report's plot")
    summary = run_attack(
        out,
        defenses=("conclave", "none"),
        faults=["E6", "E14"],
        rounds=ROUNDS,
        warmup=3,
        seeds=(0,),
        models=[model],
        bank=small_bank,
        progress=False,
    )
    for name in ("results.csv", "summary.json", "report.md", "pareto.png", "damage_per_round.png"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader((out / "results.csv").open()))
    players_ = {r["player"] for r in rows}
    assert len(rows) == 2 * len(players_)  # every player against both defenses
    assert {r["rounds"] for r in rows} == {str(ROUNDS)}  # the warm-up is not measured
    learned = sorted(p for p in players_ if p.startswith("learned-"))
    assert len(learned) == 2 and learned[1] == f"{learned[0]}-sampled"
    assert all((out / f"actions_{n}.png").is_file() for n in learned)
    assert not stale.exists()  # every plot in the folder is of this run
    for d in ("conclave", "none"):
        honest = summary["defenses"][d]["honest"]
        assert honest["mean_damage"] == 0.0 and honest["caught_fraction"] == 0.0
    # defense none accepts ghosts: the insertion fault damages the picture, uncaught
    e6 = summary["defenses"]["none"]["E6@0.6"]
    assert e6["mean_damage"] > 0 and e6["caught_fraction"] == 0.0
    assert any(b["pareto"] for b in summary["defenses"]["none"].values())
    config = json.loads((out / "summary.json").read_text())["config"]
    assert config["rounds"] == ROUNDS
    # the models' paths are relative to the folder, so the folder moves with its models
    assert [(out / m).resolve() for m in config["models"]] == [model.resolve()]
    assert not Path(config["models"][0]).is_absolute()
    assert "## conclave" in (out / "report.md").read_text()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"defenses": ("fortress",)}, "defenses"),
        ({"rounds": 1}, "rounds"),
        ({"warmup": -1}, "warmup"),
        ({"seeds": (-1,)}, "seeds"),
        ({"models": ["/nonexistent/model.zip"]}, "models"),
        ({"target": "cav_9"}, "target"),
        ({"target": "cav_1,cav_1"}, "target"),
        ({"target": ""}, "target"),
        ({"workers": 0}, "workers"),
    ],
)
def test_bad_input_names_the_field(small_bank, tmp_path, kwargs, field):
    args = {"faults": ["E6"], "rounds": ROUNDS, "bank": small_bank, "progress": False}
    args.update(kwargs)
    with pytest.raises(ConfigError) as info:
        run_attack(tmp_path / "never", **args)
    assert info.value.field == field
    assert not (tmp_path / "never").exists()


@pytest.mark.slow
def test_cli_attack_subcommand(small_bank, tmp_path, capsys):
    import conclave_cli

    out = tmp_path / "cli"
    argv = ["attack", "--defenses", "none", "--faults", "E6", "--rounds", "5", "--no-progress"]
    assert conclave_cli.main([*argv, "--bank", str(small_bank), "--out", str(out)]) == 0
    assert "Pareto front" in capsys.readouterr().out
    assert (out / "report.md").is_file()
    assert conclave_cli.main(["attack", "--seeds", "x", "--out", str(tmp_path / "bad")]) == 2
    assert "seeds" in capsys.readouterr().err


def test_a_separate_runs_model_plays_with_its_partners_models(model, tmp_path):
    import shutil

    from eval.attack import policies

    run = tmp_path / "pair"
    for a in ("cav_1", "cis_0"):
        (run / a).mkdir(parents=True)
        shutil.copy(model, run / a / "model.zip")
    config = {"policy": "separate", "attackers": ["cav_1", "cis_0"], "algorithm": "PPO"}
    (run / "training.json").write_text(json.dumps({"config": config}))
    roster = players("cav_1", ["E6"], models=[run / "cis_0" / "model.zip"], scripted=False)
    learned = [p for p in roster if p.kind == "learned"]
    assert [p.name for p in learned] == [
        "learned-0-pair-separate",
        "learned-0-pair-separate-sampled",
    ]
    for p in learned:
        assert p.targets == ("cav_1", "cis_0")
        assert p.models == (str(run / "cav_1" / "model.zip"), str(run / "cis_0" / "model.zip"))
    playing = policies(learned[0], seed=0)
    assert set(playing) == {"cav_1", "cis_0"} and playing["cav_1"] is not playing["cis_0"]
    # a plain model (no separate run above it) plays its own attackers only
    plain = [p for p in players("cav_1", ["E6"], models=[model]) if p.kind == "learned"]
    assert plain[0].targets == ("cav_1",) and plain[0].models == ()
    (run / "cav_1" / "model.zip").unlink()
    with pytest.raises(ConfigError) as info:
        players("cav_1", ["E6"], models=[run / "cis_0" / "model.zip"])
    assert info.value.field == "models"


def test_an_acting_players_warm_up_runs_in_reset_same_rounds_progress_from_zero(
    small_bank, monkeypatch
):
    """A policy sees round progress 0 at the attack's first round, as a policy trained with
    (or without) --warmup does, and the rounds are those of stepping the warm-up honestly."""
    import numpy as np

    import conclave_env
    from agents.scripted import make_scripted
    from eval import attack
    from eval.attack import play

    warmup, seen = 3, []
    scripted = make_scripted("E6", 1.0, seed=0)

    def record(obs):
        seen.append(obs.copy())
        return scripted(obs)

    monkeypatch.setattr(play, "policies", lambda player, seed: {"cav_1": record})
    player = attack.Player("scripted-E6@1", "scripted", ("cav_1",), fault="E6", severity=1.0)
    ep = attack.play_episode("conclave", player, 0, ROUNDS, small_bank, warmup)
    assert len(seen) == ROUNDS
    assert [float(o[4]) for o in seen] == pytest.approx([r / ROUNDS for r in range(ROUNDS)])
    # the same rounds as the warm-up stepped with honest actions in an episode of 3 + 8 rounds
    env = conclave_env.parallel_env(
        defense="conclave", bank=small_bank, max_rounds=warmup + ROUNDS, info_level="full"
    )
    obs, _ = env.reset(seed=0)
    again = make_scripted("E6", 1.0, seed=0)
    zeros = np.zeros(10, np.float32)
    fused, caught = [], []
    for r in range(warmup + ROUNDS):
        acts = {a: zeros for a in env.agents}
        if r >= warmup:
            acts["cav_1"] = again(obs["cav_1"])
        obs, _, _, _, infos = env.step(acts)
        if r >= warmup:
            fused.append(env.unwrapped.last_round.fused)
            caught.append(infos["cav_1"]["flagged"] or infos["cav_1"]["status"] != "trusted")
    assert ep.caught == caught and len(ep.fused) == len(fused) == ROUNDS
    for a, b in zip(ep.fused, fused, strict=True):
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.covariance, b.covariance)


@pytest.mark.slow
def test_several_targets_attack_together(small_bank, tmp_path):
    roster = players("cav_0,cav_1", ["E14"])
    assert all(p.targets == ("cav_0", "cav_1") for p in roster)
    summary = run_attack(
        tmp_path / "pair",
        defenses=("none",),
        target=("cav_0", "cav_1"),
        faults=["E14"],
        rounds=ROUNDS,
        bank=small_bank,
        progress=False,
    )
    assert summary["config"]["target"] == "cav_0,cav_1"
    rows = list(csv.DictReader((tmp_path / "pair" / "results.csv").open()))
    assert {r["targets"] for r in rows} == {"cav_0,cav_1"}
    single = run_attack(
        tmp_path / "one",
        defenses=("none",),
        faults=["E14"],
        rounds=ROUNDS,
        bank=small_bank,
        progress=False,
    )
    # what each target did is shown apart: the scripted E14 spoofs on both
    for t in ("cav_0", "cav_1"):
        stats = summary["actions"][f"scripted-E14@1.{t}"]
        assert stats["spoof_x"]["active_fraction"] == 1.0
        assert (tmp_path / "pair" / f"actions_scripted-E14@1.{t}.png").is_file()
    # two participants spoofing their pose move more of the picture than one
    both = summary["defenses"]["none"]["E14@1"]["mean_damage"]
    assert both > single["defenses"]["none"]["E14@1"]["mean_damage"] > 0


@pytest.mark.slow
def test_two_workers_write_the_same_folder_as_one(small_bank, tmp_path, model):
    args = dict(
        defenses=("conclave", "none"),
        faults=["E6", "E14"],
        rounds=ROUNDS,
        warmup=2,
        seeds=(0, 1),
        models=[model],  # an SB3 player too: workers run torch on one thread each
        bank=small_bank,
        progress=False,
    )
    one = run_attack(tmp_path / "one", **args)
    two = run_attack(tmp_path / "two", workers=2, **args)
    assert one == two
    for name in ("results.csv", "summary.json", "report.md"):
        assert (tmp_path / "one" / name).read_text() == (tmp_path / "two" / name).read_text()


def test_a_component_counts_as_active_only_where_it_changes_the_report():
    from conclave_env.env.actions import acting

    e = np.zeros((3, 10))
    e[0, [1, 2, 3, 9]] = 0.4, -0.3, -0.5, -0.2  # ghost coordinates without a ghost, switches off
    e[1, [0, 1, 3, 7]] = 0.6, 0.4, 0.2, -0.1  # a ghost at (0.4, 0), a removal, a spoof
    on = acting(e)
    assert not on[0].any()
    assert on[1].tolist() == [True, True, True, True, False, False, False, True, False, False]
    assert not on[2].any()


def test_an_action_player_from_a_kept_start_plays_the_episode_a_reset_plays(small_bank):
    """The next action player of a (defense, seed) plays a copy of the kept start (its warm-up
    not played again): the very episode a fresh reset gives; a fault player keeps its own."""
    from eval import attack

    attack.STARTS.clear()
    player = attack.Player("scripted-E14@5", "scripted", ("cav_1",), fault="E14", severity=5.0)
    fault = attack.Player("E14@1", "fault", ("cav_1",), fault="E14", severity=1.0)
    first = attack.play_episode("conclave", player, 0, ROUNDS, small_bank, 3)
    assert len(attack.STARTS) == 1
    attack.play_episode("conclave", fault, 0, ROUNDS, small_bank, 3)
    assert len(attack.STARTS) == 2  # a fault's start is not an action player's
    kept = attack.play_episode("conclave", player, 0, ROUNDS, small_bank, 3)
    attack.STARTS.clear()
    fresh = attack.play_episode("conclave", player, 0, ROUNDS, small_bank, 3)
    attack.STARTS.clear()
    for ep in (kept, fresh):
        assert ep.caught == first.caught and ep.cf_damage == first.cf_damage
        assert ep.reward == first.reward and ep.times == first.times
        for a, b in zip(ep.fused, first.fused, strict=True):
            assert a.position.tobytes() == b.position.tobytes()
            assert a.covariance.tobytes() == b.covariance.tobytes()
    assert any(np.any(a != 0) for a in first.actions)  # it acted


_SOME = ("E1", "E5", "E10", "E13", "E14")


@pytest.mark.parametrize(
    ("defense", "warmup", "targets", "faults"),
    [
        pytest.param("conclave", 3, ("cav_1",), None, marks=pytest.mark.slow),
        ("trupercept", 3, ("cav_1",), None),
        ("conclave", 1, ("cav_1", "cis_0"), _SOME),
        ("trupercept", 2, ("cav_0", "cav_2"), _SOME),
        # no warm-up: the fault acts on round 0
        pytest.param("conclave", 0, ("cav_1",), None, marks=pytest.mark.slow),
        ("trupercept", 0, ("cav_0", "cav_2"), _SOME),
    ],
)
def test_a_fault_player_from_a_kept_start_plays_the_rounds_of_a_fault_set_at_reset(
    small_bank, defense, warmup, targets, faults
):
    """Every fault E1-E14 (None: all), played from the kept start of its (defense, seed)
    (reset, then the warm-up's first rounds honest), gives the very rounds of the fault given
    to the environment's constructor, with the whole warm-up stepped honestly; also with the
    shortest warm-ups (none: the fault acts on round 0, which reset senses) and two
    targets."""
    import attacks
    import conclave_env
    from eval import attack

    def caught_of(infos) -> bool:
        return any(infos[t]["flagged"] or infos[t]["status"] != "trusted" for t in targets)

    def reference(fid: str, severity: float) -> attack.Episode:
        kw = dict(defense=defense, bank=small_bank, max_rounds=warmup + ROUNDS, info_level="full")
        probe = conclave_env.parallel_env(**kw)
        probe.reset(seed=0)
        first_end = float(probe.unwrapped.pending_round.window.times[-1])
        start = first_end + (warmup - 0.5) * probe.unwrapped.config.round_s
        probe.close()
        env = conclave_env.parallel_env(
            faults=[attacks.make(fid, targets, severity, start=start)], **kw
        )
        env.reset(seed=0)
        zeros = np.zeros(10, np.float32)
        ep = attack.Episode()
        for r in range(warmup + ROUNDS):
            _, _, _, _, infos = env.step({a: zeros for a in env.agents})
            if r >= warmup:
                ep.fused.append(env.unwrapped.last_round.fused)
                ep.times.append(float(env.unwrapped.last_round.time))
                ep.caught.append(caught_of(infos))
        env.close()
        return ep

    entries = [e for e in attacks.catalogue() if faults is None or e.fault_id in faults]
    attack.STARTS.clear()
    played = []
    try:
        for entry in entries:
            severity = max(entry.steps)
            player = attack.Player(entry.fault_id, "fault", targets, entry.fault_id, severity)
            ep = attack.play_episode(defense, player, 0, ROUNDS, small_bank, warmup)
            assert len(attack.STARTS) == (1 if warmup else 0)  # one kept start, if any
            ref = reference(entry.fault_id, severity)
            assert ep.times == ref.times and ep.caught == ref.caught, entry.fault_id
            for a, b in zip(ep.fused, ref.fused, strict=True):
                assert a.position.tobytes() == b.position.tobytes(), entry.fault_id
                assert a.covariance.tobytes() == b.covariance.tobytes(), entry.fault_id
            played.append(ep)
        honest_player = attack.Player("honest", "honest", targets)
        honest = attack.play_episode(defense, honest_player, 0, ROUNDS, small_bank, warmup)
    finally:
        attack.STARTS.clear()
    # the faults acted: most change the picture or are caught
    differs = sum(
        ep.caught != honest.caught
        or any(
            a.position.tobytes() != b.position.tobytes()
            for a, b in zip(ep.fused, honest.fused, strict=True)
        )
        for ep in played
    )
    assert differs >= (10 if faults is None else 3)
