"""What a fault's N means in a campaign: E14's N participants (or metres), E5's options."""

from __future__ import annotations

import pytest

from conclave_cli.eval import fault_options
from conclave_env.errors import ConfigError
from eval.spec import CampaignSpec


def test_campaign_turns_e14_n_into_that_many_targets_like_e13() -> None:
    spec = CampaignSpec.create("paper", faults=["E13", "E14"], defenses=["conclave"], runs=1)
    assert spec.severities["E14"] == (1.0, 2.0, 3.0, 4.0)
    for t in spec.tests():
        if t.fault in ("E13", "E14"):
            assert len(t.targets) == int(t.severity)
    by = {(t.fault, t.severity): t.targets for t in spec.tests()}
    assert by[("E13", 3.0)] == by[("E14", 3.0)]  # the same run's first three targets


def test_campaign_e14_metres_option_is_one_target_at_metre_steps() -> None:
    spec = CampaignSpec.create(
        "paper",
        faults=["E14"],
        defenses=["conclave"],
        runs=1,
        fault_options={"E14": {"n": "metres"}},
    )
    assert spec.severities["E14"] == (1.0, 2.0, 5.0, 10.0)
    assert {len(t.targets) for t in spec.tests() if t.fault == "E14"} == {1}
    assert spec.to_json()["fault_options"] == {"E14": {"n": "metres"}}
    plain = CampaignSpec.create("paper", faults=["E14"], defenses=["conclave"], runs=1)
    assert "fault_options" not in plain.to_json()  # the default reading: the JSON of before
    assert plain.fingerprint() != spec.fingerprint()


def test_campaign_fault_options_are_checked() -> None:
    with pytest.raises(ConfigError, match="fault_options"):
        CampaignSpec.create(faults=["E5"], fault_options={"E5": {"per": "frame"}})
    with pytest.raises(ConfigError, match="fault_options"):
        CampaignSpec.create(faults=["E5"], fault_options={"E14": {"n": "metres"}})
    with pytest.raises(ConfigError, match="fault_options"):
        CampaignSpec.create(faults=["E5"], fault_options={"E5": {"colour": "red"}})
    with pytest.raises(ConfigError) as exc:
        CampaignSpec.create(faults=["E14"], fault_options={"E14": {"n": "feet"}})
    assert "feet" in str(exc.value)
    spec = CampaignSpec.create(faults=["E5"], fault_options={"E5": {"per": "detection"}})
    assert spec.fault_options == {"E5": {"per": "detection"}}


def test_cli_fault_option_parsing() -> None:
    assert fault_options(["E5:per=detection", "E14:n=metres", "E14:offset_m=3"]) == {
        "E5": {"per": "detection"},
        "E14": {"n": "metres", "offset_m": 3.0},
    }
    for bad in ("E5", "E5:per", "E5:=x", ":per=x"):
        with pytest.raises(ConfigError, match="fault_option"):
            fault_options([bad])
