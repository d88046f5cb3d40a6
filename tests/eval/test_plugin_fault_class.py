"""A fault registered after eval was imported keeps its class in the campaign's tables."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import pytest

import eval.runner  # noqa: F401 - imported before the fault below is registered
from conclave_env.report import SensingReport
from conclave_env.stages import FAULTS, Fault, ReportContext, Stage
from eval.campaign import run_campaign
from eval.runner import fault_class
from eval.spec import LEARNED, CampaignSpec


@pytest.fixture
def late_fault():
    """A report fault (class "sensor_extrinsics") registered now, after every import."""

    @dataclass
    class LateShift(Fault, fault_id="E97"):
        """Shifts the target's reported tracks by N metres east."""

        stage = Stage.REPORT
        name: ClassVar[str] = "late shift"
        fault_class: ClassVar[str] = "sensor_extrinsics"
        unit: ClassVar[str] = "m"
        severity_range: ClassVar[tuple[float, float]] = (0.0, 50.0)
        steps: ClassVar[tuple[float, ...]] = (10.0,)

        def tamper_report(
            self, report: SensingReport, rng: np.random.Generator, context: ReportContext
        ) -> SensingReport:
            if report.sender not in self.target:
                return report
            t = report.tracks
            return report.with_tracks(replace(t, position=t.position + [self.severity, 0.0]))

    yield "E97"
    FAULTS.unregister("E97")


def test_fault_class_reads_the_catalogue_at_use(late_fault):
    assert fault_class(late_fault) == "sensor_extrinsics"
    assert fault_class("E2") != "none" and fault_class(LEARNED) == "learned"
    assert fault_class("no-such-fault") == "none"


def test_a_late_fault_keeps_its_class_in_results_and_summary(late_fault, small_bank, tmp_path):
    spec = CampaignSpec.create(
        faults=[late_fault],
        defenses=["none"],
        runs=1,
        severities={late_fault: [10.0]},
        start_range=(20, 20),
    )
    run_campaign(spec, tmp_path, workers=1, bank=small_bank, progress=False)
    with open(tmp_path / "results.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["fault"] == late_fault]
    assert rows and {r["fault_class"] for r in rows} == {"sensor_extrinsics"}
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert list(summary["defenses"]["none"]["classes"]) == ["sensor_extrinsics"]
