"""Policy families (agents/families.py): one registry the search, the benchmark and the CLI read."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

import numpy as np
import pytest

import conclave_cli
from agents.families import FAMILIES, family_names, register_family
from agents.learned import LearnedPolicy
from agents.linear import LinearAttack
from conclave_env.env.actions import ACTION_SIZE
from conclave_env.errors import ConfigError
from eval.benchmark import BenchmarkSpec, default_families
from training.search import search_attacker


class ConstantAttack:
    """A toy family: per attacker one constant raw action (10 parameters)."""

    PER_ATTACKER = ACTION_SIZE

    def __init__(self, attackers: Sequence[str], values: np.ndarray) -> None:
        self.attackers = tuple(attackers)
        self.values = np.asarray(values, dtype=np.float64).reshape(len(self.attackers), -1)

    @staticmethod
    def from_vector(attackers: Sequence[str], vector: np.ndarray) -> ConstantAttack:
        return ConstantAttack(attackers, vector)

    def policy(self, attacker: str):
        value = np.clip(self.values[self.attackers.index(attacker)], -1, 1).astype(np.float32)
        return lambda observation: value

    def to_json(self) -> dict:
        return {
            "algorithm": "CEM",
            "family": "constant",
            "attackers": {a: self.values[i].tolist() for i, a in enumerate(self.attackers)},
        }

    @staticmethod
    def from_json(data: Mapping) -> ConstantAttack:
        return ConstantAttack(tuple(data["attackers"]), np.array(list(data["attackers"].values())))


@pytest.fixture
def constant():
    family_names()  # the project's own families first
    register_family("constant")(ConstantAttack)
    yield "constant"
    FAMILIES.unregister("constant")


def test_the_projects_families_come_first_in_a_fixed_order():
    assert family_names()[:2] == ("linear", "adaptive")
    assert FAMILIES.lookup("linear") is LinearAttack


def test_a_plugin_family_is_searched(constant, small_bank, tmp_path):
    model = search_attacker(
        "none",
        "cav_1",
        iterations=1,
        population=2,
        episodes=1,
        max_rounds=3,
        bank=small_bank,
        out=tmp_path / "search",
        progress=False,
        tensorboard=False,
        family=constant,
    )
    data = json.loads(model.read_text())
    assert data["family"] == "constant" and len(data["attackers"]["cav_1"]) == ACTION_SIZE
    record = json.loads((tmp_path / "search" / "training.json").read_text())
    assert record["config"]["parameters"] == ACTION_SIZE  # the family's own size
    # the saved model plays through the same loader as the project's families
    assert isinstance(LinearAttack.load(model), ConstantAttack)
    action = LearnedPolicy(model, "CEM")(np.zeros(64, np.float32))
    np.testing.assert_array_equal(action, np.clip(data["attackers"]["cav_1"], -1, 1))


def test_a_plugin_family_is_among_the_benchmarks_defaults(constant):
    assert default_families() == ("linear", "adaptive", "constant")
    assert BenchmarkSpec.create("quick").families == ("linear", "adaptive", "constant")
    assert BenchmarkSpec.create("quick", families=("constant",)).families == ("constant",)


def test_a_plugin_family_is_a_choice_of_the_cli(constant, capsys):
    parser = conclave_cli.build_parser()
    bench = parser._subparsers._group_actions[0].choices["benchmark"]
    assert "linear, adaptive, constant" in bench.format_help().replace("\n", " ").replace("  ", " ")
    args = parser.parse_args(["benchmark", "--families", "constant"])
    assert args.families == "constant"


def test_an_unknown_family_names_the_field(tmp_path, capsys):
    with pytest.raises(ConfigError) as err:
        search_attacker("none", "cav_1", family="lstm", out=tmp_path / "s", progress=False)
    assert err.value.field == "family"
    assert not (tmp_path / "s").exists()
    with pytest.raises(ConfigError) as err:
        BenchmarkSpec.create("quick", families=("lstm",))
    assert err.value.field == "families"
    code = conclave_cli.main(["benchmark", "--families", "lstm", "--out", str(tmp_path / "b")])
    assert code == 2 and "families" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
