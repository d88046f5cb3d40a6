"""``conclave benchmark`` (eval/benchmark.py): tiny budgets on the small scene bank."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import pytest

import conclave_cli
from conclave_env.defense import DEFENSES, register_defense
from conclave_env.defense.compose import ComposedDefense
from conclave_env.errors import ConfigError
from eval.benchmark import BenchmarkSpec, default_defenses, run_benchmark

TINY = {
    "faults": ["E10"],
    "severities": {"E10": [1.0]},
    "start_range": (30, 30),
    "attack_seeds": (0,),
    "attack_rounds": 6,
    "warmup": 2,
    "iterations": 1,
    "population": 2,
    "cost_rounds": 3,
    "targets": ("cav_1", "cav_1+cav_2"),  # a participant and a colluding pair
}


def tiny(defenses=("conclave", "none"), **kw) -> BenchmarkSpec:
    return BenchmarkSpec.create("quick", list(defenses), **{**TINY, **kw})


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]
    return sorted(rows, key=lambda r: json.dumps(r, sort_keys=True))


def content(out: Path) -> dict:
    """Everything the folder says, but the times (its cost and the parts' wall and CPU)."""
    board = json.loads((out / "leaderboard.json").read_text())
    board.pop("raw_highway_steps_per_s")
    for row in board["rows"]:
        row.pop("cost")
    record = json.loads((out / "benchmark.json").read_text())
    got = {"leaderboard": board, "spec": record["spec"], "seeds": record["seeds"]}
    got["campaign"] = _rows(out / "campaign" / "results.csv")
    for path in sorted(out.glob("attack/*/*/results.csv")):
        got[str(path.relative_to(out))] = _rows(path)
    for path in sorted(out.glob("search/*/*/*/model.json")):
        got[str(path.relative_to(out))] = json.loads(path.read_text())
    cost = json.loads((out / "cost.json").read_text())
    got["cost_defenses"] = sorted(cost["defenses"])
    return got


@pytest.fixture(scope="module")
def one_worker(small_bank, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "one"
    run_benchmark(tiny(), out, workers=1, bank=small_bank, progress=False)
    return out


@pytest.mark.slow
def test_the_folder_holds_every_part_and_a_row_per_defense(one_worker):
    board = json.loads((one_worker / "leaderboard.json").read_text())
    pair = "cav_1+cav_2"
    assert [(r["defense"], r["target"]) for r in board["rows"]] == [
        ("conclave", "cav_1"),
        ("conclave", pair),
        ("none", "cav_1"),
        ("none", pair),
    ]
    for row in board["rows"]:
        assert set(row["attackers"]) == {"best_fault", "best_scripted", "linear", "adaptive"}
        assert row["attackers"]["best_fault"]["player"] == "E10@1"
        assert row["attackers"]["best_scripted"] is None  # E10 has no scripted attacker
        assert row["cost"]["rounds_per_s"] > 0
        assert row["search"]["adaptive"]["iterations"] == 1
    conclave, conclave_pair, none, _ = board["rows"]
    assert conclave["detection"]["classes"]["communication"] == 1.0  # E10: rejected at once
    assert conclave_pair["detection"] == conclave["detection"]  # the defense's, in each row
    assert none["detection"]["all"] == 0.0
    # the pair's attackers act together: its fault player and its searched models name both
    rows = _rows(one_worker / "attack" / "conclave" / pair / "results.csv")
    assert {r["targets"] for r in rows if r["kind"] == "fault"} == {"cav_1,cav_2"}
    model = json.loads(
        (one_worker / "search" / "none" / pair / "linear" / "model.json").read_text()
    )
    assert sorted(model["attackers"]) == ["cav_1", "cav_2"]
    for name in ("leaderboard.md", "detection.png", "pareto.png", "adaptivity.png", "cost.json"):
        assert (one_worker / name).stat().st_size > 0
    md = (one_worker / "leaderboard.md").read_text()
    assert f"| conclave | {pair} |" in md and "| target |" in md and "adaptive gain" in md
    assert md.count("| none | 0% |") == 1  # detection: one row per defense
    record = json.loads((one_worker / "benchmark.json").read_text())
    assert record["seeds"]["attack_held_out"] == [0]
    assert record["seeds"]["search_training_episodes"]["first"] >= 2_000_000
    assert set(record["parts"]) == {"campaign", "search", "attack", "cost"}
    model = json.loads(
        (one_worker / "search" / "none" / "cav_1" / "adaptive" / "model.json").read_text()
    )
    assert model["family"] == "adaptive"


@pytest.mark.slow
def test_two_workers_write_the_same_folder_as_one(one_worker, small_bank, tmp_path):
    run_benchmark(tiny(), tmp_path / "two", workers=2, bank=small_bank, progress=False)
    assert content(tmp_path / "two") == content(one_worker)


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed")
def test_ray_writes_the_same_folder_as_one_worker(one_worker, small_bank, tmp_path):
    import ray

    try:
        run_benchmark(
            tiny(), tmp_path / "ray", workers=2, backend="ray", bank=small_bank, progress=False
        )
    finally:
        ray.shutdown()
    assert content(tmp_path / "ray") == content(one_worker)


@pytest.mark.slow
def test_resume_recomputes_nothing_and_a_second_run_needs_it(one_worker, small_bank):
    marks = {p: p.stat().st_mtime_ns for p in one_worker.rglob("done.json")}
    models = {p: p.read_bytes() for p in one_worker.glob("search/*/*/*/model.json")}
    assert len(marks) == 12  # 2 defenses x 2 targets x (2 searches + 1 attack discovery)
    with pytest.raises(ConfigError) as err:
        run_benchmark(tiny(), one_worker, workers=1, bank=small_bank, progress=False)
    assert err.value.field == "out"
    with pytest.raises(ConfigError) as err:
        run_benchmark(tiny(iterations=2), one_worker, resume=True, bank=small_bank, progress=False)
    assert err.value.field == "resume"
    run_benchmark(tiny(), one_worker, workers=1, resume=True, bank=small_bank, progress=False)
    assert {p: p.stat().st_mtime_ns for p in one_worker.rglob("done.json")} == marks
    assert {p: p.read_bytes() for p in one_worker.glob("search/*/*/*/model.json")} == models


@pytest.mark.slow
def test_the_rl_part_trains_ppo_per_target_and_plays_it(small_bank, tmp_path):
    pytest.importorskip("stable_baselines3")
    spec = tiny(defenses=("none",), targets=("cav_1",), families=("linear",), rl_timesteps=32)
    board = run_benchmark(spec, tmp_path / "rl", workers=1, bank=small_bank, progress=False)
    assert set(board["rows"][0]["attackers"]) == {"best_fault", "best_scripted", "linear", "ppo"}
    assert (tmp_path / "rl" / "rl" / "none" / "cav_1" / "model.zip").is_file()
    assert "rl" in json.loads((tmp_path / "rl" / "benchmark.json").read_text())["parts"]


@pytest.fixture
def plugin():
    @register_defense("bench-plugin")
    def factory(config=None):
        return ComposedDefense(None, None, "none", name="bench-plugin")

    yield "bench-plugin"
    DEFENSES.unregister("bench-plugin")


def test_a_plugin_defense_is_among_the_defaults(plugin):
    assert plugin in default_defenses()
    assert plugin in BenchmarkSpec.create("quick").defenses
    for name in ("conclave", "trupercept", "none", "conclave-nofloor", "trupercept-iou"):
        assert name in default_defenses()


@pytest.mark.slow
def test_a_plugin_defense_gets_its_row(plugin, small_bank, tmp_path):
    board = run_benchmark(
        tiny(defenses=(plugin,), families=("adaptive",), targets=("cav_1",)),
        tmp_path / "p",
        workers=1,
        bank=small_bank,
        progress=False,
    )
    assert [r["defense"] for r in board["rows"]] == [plugin]
    assert set(board["rows"][0]["attackers"]) == {"best_fault", "best_scripted", "adaptive"}


def test_the_quick_preset_attacks_cav_1_and_the_full_one_four_targets():
    assert BenchmarkSpec.create("quick").targets == ("cav_1",)
    # a CAV, a CIS, the CAV that leaves the junction first on the default bank, a pair
    assert BenchmarkSpec.create("full").targets == ("cav_1", "cis_0", "cav_3", "cav_1+cav_2")
    spec = BenchmarkSpec.create("quick", targets="cav_2, cis_1+cav_0")
    assert spec.targets == ("cav_2", "cis_1+cav_0")
    assert spec.fingerprint() != BenchmarkSpec.create("quick").fingerprint()


def test_cli_targets_reach_the_spec(monkeypatch, tmp_path):
    from eval import benchmark

    seen = {}

    def fake(spec, out, **kw):
        seen["spec"] = spec
        return {"targets": list(spec.targets), "rows": []}

    monkeypatch.setattr(benchmark, "run_benchmark", fake)
    argv = ["benchmark", "--targets", "cav_1,cav_1+cav_2", "--out", str(tmp_path / "b")]
    assert conclave_cli.main(argv) == 0
    assert seen["spec"].targets == ("cav_1", "cav_1+cav_2")
    assert conclave_cli.main(["benchmark", "--target", "cis_0", "--out", str(tmp_path)]) == 0
    assert seen["spec"].targets == ("cis_0",)


@pytest.mark.parametrize(
    "folder", ["quick", "quick-warmup60", "adaptivity", "full", "full-ablations"]
)
def test_committed_leaderboards_render_from_their_json(folder):
    """Each committed leaderboard.md is what the leaderboard's code renders from its
    leaderboard.json: boards with a ``targets`` list and boards naming one ``target``."""
    from eval.benchmark_report import markdown

    path = Path(__file__).parents[2] / "docs" / "results" / "benchmark" / folder
    board = json.loads((path / "leaderboard.json").read_text())
    assert markdown(board) == (path / "leaderboard.md").read_text()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"preset": "huge"}, "preset"),
        ({"defenses": ["nope"]}, "defenses"),
        ({"defenses": []}, "defenses"),
        ({"defenses": ["none", "none"]}, "defenses"),
        ({"iterations": 0}, "iterations"),
        ({"population": 1}, "population"),
        ({"attack_seeds": (-1,)}, "attack_seeds"),
        ({"attack_seeds": "0"}, "attack_seeds"),
        ({"families": ("lstm",)}, "families"),
        ({"targets": ""}, "targets"),
        ({"targets": ()}, "targets"),
        ({"targets": ("cav_9",)}, "targets"),
        ({"targets": "cav_1+cav_9"}, "targets"),
        ({"targets": "cav_1+cav_1"}, "targets"),
        ({"targets": "cav_1,cav_1"}, "targets"),
        ({"targets": (1,)}, "targets"),
        ({"faults": ["E99"]}, "faults"),
        ({"colour": 1}, "colour"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_input_names_the_field(kwargs, field):
    kwargs = dict(kwargs)
    preset = kwargs.pop("preset", "quick")
    defenses = kwargs.pop("defenses", None)
    seed = kwargs.pop("seed", 0)
    with pytest.raises(ConfigError) as err:
        BenchmarkSpec.create(preset, defenses, seed, **kwargs)
    assert err.value.field == field


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--defenses", "nope"], "defenses"),
        (["--attack-seeds", "a"], "attack_seeds"),
        (["--workers", "2", "--address", "x"], "address"),
        (["--bank", "/nonexistent-bank"], "not a scene bank"),
    ],
)
def test_cli_bad_input_is_one_line_not_a_traceback(argv, message, tmp_path, capsys):
    code = conclave_cli.main(["benchmark", *argv, "--out", str(tmp_path / "b"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "b").exists()  # nothing written before the input is checked
