"""Detection regression, fault by fault: E1-E14 in the environment under CONClave and TruPercept.

For each defense and fault, one severity the defense catches in every run (or 8-9 of 10) of the
paper-protocol campaign (docs/results/paper/results.csv) is played in one seeded quick-protocol
run on the test bank; the target must be detected (E7: see its comment below). The severities
are ones at which the paper campaign saw no false alarm for that defense, so under CONClave no
honest participant may be flagged either, including in the run's fault-free test. Only
verdicts are asserted (detected, false alarms, honest count): the seeded runs are far from the
detection thresholds, so they are the same on every x86-64 or arm64 CPU.

Left out, on purpose:
- TruPercept on E7-E12: the paper campaign shows it misses them (0-2 of 10 at every severity:
  it trusts the wire, E10-E12, and does not see localization or covariance faults, E7-E9);
  on E1, E2, E6 and E14: see the comment on TRUPERCEPT below; CONClave on E5: see CONCLAVE.
- False alarms under TruPercept: the documented behaviour (README.md, "What it measures") is that
  honest reporters' scores fall beside a faulty one (26 % false alarms), so only its detection of
  the target is asserted.
"""

from __future__ import annotations

import pytest

from eval.runner import run_group
from eval.spec import CampaignSpec

# With imperfect honest sensing (the default) and E4/E5 acting before local fusion, E1 at 5 deg
# and E4 at 0.5 are missed in the test-bank run (E1 and E4 are asserted at their highest
# severity), and E5 is missed even at 1.0 (peak 1.19x): left out until the paper campaign
# says what CONClave catches of it.
CONCLAVE = {
    "E1": 10.0,
    "E2": 10.0,
    "E3": 9.0,
    "E4": 1.0,
    "E6": 1.0,
    # E7 is caught at 100 % in every paper run (default bank); in the slower traffic of the
    # 215 s test bank, 100 % peaks at 1.15-1.23x (campaign seeds 0-3): 300 % is asserted
    "E7": 300.0,
    "E8": 95.0,
    "E9": 50.0,
    "E10": 1.0,
    "E11": 1.0,
    "E12": 1.0,
    "E13": 1.0,
    "E14": 1.0,  # one spoofer, one lane width off (8 of 10 in the paper-protocol runs)
}
# TruPercept: the faults it catches at the highest severity in the test-bank run. It misses E1,
# E2 and E6 there even at their highest severity (peaks 1.02, 1.18, 1.01), and E14, as it
# scores own locations only (the TruPercept behind docs/results/paper/results.csv scored more);
# the paper-protocol campaign with this TruPercept catches E3, E4 and E13 at these severities
# in 8-10 of 10 runs. E5 at 1.0 is missed in the test-bank run as the campaign's sensing-stage
# faults act from the round ending at their start (the paper campaign: 9 of 10 at 1.0).
TRUPERCEPT = {
    "E3": 10.0,
    "E4": 1.0,
    "E13": 1.0,
}
SEVERITIES = {"conclave": CONCLAVE, "trupercept": TRUPERCEPT}

pytestmark = pytest.mark.slow


def campaign_rows(defense: str, bank) -> dict[str, dict]:
    """One quick-protocol run (seed 0, fault start 120-150 s) of every fault at its severity."""
    sev = SEVERITIES[defense]
    spec = CampaignSpec.create(
        "quick",
        faults=list(sev),
        defenses=[defense],
        runs=1,
        severities={f: [s] for f, s in sev.items()},
    )
    rows = [row for row, _ in run_group(spec, spec.tests(), bank)]
    return {row["fault"]: row for row in rows}


@pytest.fixture(scope="module")
def results(small_bank):
    cache: dict[str, dict] = {}

    def get(defense: str) -> dict[str, dict]:
        if defense not in cache:
            cache[defense] = campaign_rows(defense, small_bank)
        return cache[defense]

    return get


@pytest.mark.parametrize("fault", list(CONCLAVE))
def test_conclave_detects_without_false_alarm(results, fault):
    row = results("conclave")[fault]
    assert row["detected"] == 1, row
    assert row["false_alarms"] == 0, row


def test_conclave_fault_free_run_raises_no_alarm(results):
    row = results("conclave")["none"]
    assert row["false_alarms"] == 0 and row["honest"] == 6, row


@pytest.mark.parametrize("fault", list(TRUPERCEPT))
def test_trupercept_detects(results, fault):
    row = results("trupercept")[fault]
    assert row["detected"] == 1, row
