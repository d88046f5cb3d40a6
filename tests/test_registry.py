"""The registries: faults declared on their classes, defenses and trust stages by name."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

import attacks
from attacks.transmit import ByzantineDrop, Replay
from conclave_env.defense import (
    DEFENSES,
    TRUST_STAGES,
    ComposedDefense,
    Defense,
    PlainFusion,
    RoundInput,
    ScoreDirection,
    Verdict,
    make_defense,
    make_trust,
    register_defense,
    score_direction_of,
)
from conclave_env.errors import ConfigError
from conclave_env.stages import FAULTS, Fault, Stage
from tests.defense.defense_synth import ring_participants, static_reports


def test_catalogue_is_every_registered_fault_in_id_order():
    ids = [e.fault_id for e in attacks.catalogue()]
    assert ids == [f"E{i}" for i in range(1, 15)]
    for entry in attacks.catalogue():
        cls = FAULTS[entry.fault_id]
        assert entry.name == cls.name and entry.unit == cls.unit
        assert entry.stage == str(cls.stage) and entry.steps == tuple(cls.steps)
        assert entry.severity_is_count == (entry.fault_class == "communication")


@pytest.fixture
def temporary_fault():
    """Registers a throwaway fault E99 for one test, then removes it."""

    @dataclass
    class Mute(Fault, fault_id="E99"):
        name: ClassVar[str] = "mute"
        stage = Stage.REPORT
        fault_class: ClassVar[str] = "software"
        unit: ClassVar[str] = "probability"
        severity_range: ClassVar[tuple[float, float]] = (0.0, 1.0)
        steps: ClassVar[tuple[float, ...]] = (0.5, 1.0)

    yield Mute
    FAULTS.unregister("E99")


def test_a_declared_fault_is_in_the_catalogue_and_make(temporary_fault):
    entry = attacks.CATALOGUE["E99"]
    assert (entry.name, entry.stage, entry.steps) == ("mute", "report", (0.5, 1.0))
    assert [e.fault_id for e in attacks.catalogue()][-1] == "E99"
    fault = attacks.make("E99", "cav_1")
    assert isinstance(fault, temporary_fault) and fault.severity == 0.5  # the first step
    with pytest.raises(ConfigError) as err:
        attacks.make("E99", "cav_1", 2.0)
    assert err.value.field == "severity"


def test_a_taken_fault_id_is_refused(temporary_fault):
    with pytest.raises(ConfigError) as err:

        @dataclass
        class Other(Fault, fault_id="E99"):
            name: ClassVar[str] = "other"
            fault_class: ClassVar[str] = "software"
            unit: ClassVar[str] = "%"
            steps: ClassVar[tuple[float, ...]] = (1.0,)

    assert err.value.field == "fault_id" and "already registered" in str(err.value)
    assert FAULTS["E99"] is temporary_fault


@pytest.mark.parametrize(
    ("attr", "value"),
    [("steps", ()), ("steps", (5.0,)), ("unit", ""), ("name", ""), ("fault_class", "sensor")],
)
def test_an_incomplete_declaration_is_refused_naming_the_field(attr, value):
    body = {
        "name": "x",
        "fault_class": "software",
        "unit": "%",
        "severity_range": (0.0, 1.0),
        "steps": (1.0,),
        attr: value,
    }
    with pytest.raises(ConfigError) as err:
        type("Broken", (Fault,), body, fault_id="E98")
    assert err.value.field == attr
    assert "E98" not in FAULTS


def test_e12_declares_its_own_severity_mapping():
    fault = attacks.make("E12", severity=3)
    assert isinstance(fault, ByzantineDrop)
    assert fault.target == ("cav_0", "cav_1", "cav_2") and fault.severity == 0.5
    assert attacks.make("E12", severity=1, drop_fraction=0.25).severity == 0.25
    assert attacks.make("E13", severity=2).severity == 2.0  # the others keep the count


def test_defense_registry_names_and_errors():
    assert list(DEFENSES)[:4] == ["conclave", "trupercept", "none", "plain"]
    assert list(TRUST_STAGES) == ["conclave", "trupercept", "none"]
    assert make_defense("plain").name == "plain"  # no longer "none"
    assert ["conclave"] not in DEFENSES and 3 not in DEFENSES  # no TypeError for odd input
    for bad, field in [("nope", "defense"), (3, "defense"), (["conclave"], "defense")]:
        with pytest.raises(ConfigError) as err:
            make_defense(bad)
        assert err.value.field == field and "conclave" in str(err.value)
    with pytest.raises(ConfigError) as err:
        make_trust("nope")
    assert err.value.field == "trust"


def test_score_direction_comes_from_the_trust_stage():
    assert make_defense("conclave").score_direction is ScoreDirection.HIGHER_IS_WORSE
    assert make_defense("trupercept").score_direction is ScoreDirection.LOWER_IS_WORSE
    ablation = Defense(auth="conclave", consensus="bosco", trust="trupercept")
    assert isinstance(ablation, ComposedDefense) and not ablation.higher_is_worse


def test_a_defense_cannot_override_run_round():
    with pytest.raises(TypeError, match="judge"):

        class Sloppy(PlainFusion):
            def run_round(self, round_input: RoundInput) -> Verdict:
                return super().judge(round_input)


def _reports(round_index: int) -> tuple[tuple, dict]:
    infos, poses = ring_participants(4)
    truth = np.array([[0.0, 0.0], [5.0, 3.0]])
    rng = np.random.default_rng(round_index)
    return infos, static_reports(rng, infos, poses, truth, round_index, float(round_index))


@pytest.mark.parametrize("defense", ["plain", "none", "trupercept"])
def test_transmit_faults_reach_unauthenticated_defenses_through_the_base(defense):
    infos, first = _reports(0)
    d = make_defense(defense)
    d.reset(infos, np.random.default_rng(0))
    drop = ByzantineDrop("E12", ("cis_1",), 0.5, 0.0)
    replay = Replay("E13", ("cis_2",), 1.0, 0.0, victim="cis_0")
    v0 = d.run_round(RoundInput(0, 0.0, first, (drop,)))
    assert "cis_1" not in v0.agreed and set(v0.agreed) == {"cis_0", "cis_2", "cis_3"}
    _, second = _reports(1)
    v1 = d.run_round(RoundInput(1, 1.0, second, (replay,)))
    replayed = v1.agreed["cis_2"]
    assert replayed.sender == "cis_2" and replayed.round == 1
    np.testing.assert_array_equal(replayed.tracks.position, first["cis_0"].tracks.position)
    # a new episode forgets the last round's reports: nothing to replay at its round 0
    d.reset(infos, np.random.default_rng(0))
    v2 = d.run_round(RoundInput(0, 0.0, second, (replay,)))
    np.testing.assert_array_equal(
        v2.agreed["cis_2"].tracks.position, second["cis_2"].tracks.position
    )


def test_a_registered_defense_is_built_by_name():
    @register_defense("test-plain")
    def factory(config=None) -> Defense:
        return PlainFusion(config)

    try:
        assert "test-plain" in DEFENSES
        assert isinstance(make_defense("test-plain"), PlainFusion)
        with pytest.raises(ConfigError, match="already registered"):
            register_defense("test-plain")(lambda config=None: PlainFusion())
    finally:
        DEFENSES.unregister("test-plain")
    assert "test-plain" not in DEFENSES


def test_score_direction_by_name_for_readers_of_results():
    assert score_direction_of("trupercept") is ScoreDirection.LOWER_IS_WORSE
    assert score_direction_of("conclave") is ScoreDirection.HIGHER_IS_WORSE
    assert score_direction_of("not-registered") is None

    class Falling(PlainFusion):
        score_direction = ScoreDirection.LOWER_IS_WORSE

    register_defense("test-falling")(Falling)
    try:
        assert score_direction_of("test-falling") is ScoreDirection.LOWER_IS_WORSE
    finally:
        DEFENSES.unregister("test-falling")
