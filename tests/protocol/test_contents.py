"""Hostile but validly signed report contents: rejected with a reason,
never an exception out of the round or out of env.step, on the protocol and on TruPercept's
unauthenticated wire."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

import conclave_env
from conclave_env.errors import ConfigError
from conclave_env.protocol import TransmitHooks, decode
from conclave_env.report import SensingReport, TrackSet
from conclave_env.stages import Fault, Stage
from conclave_env.validation import ReportLimits, ReportValidator
from tests.protocol.conftest import Scenario, make_reports, roster


def _tracks(k: int, cov: np.ndarray | None = None) -> TrackSet:
    rng = np.random.default_rng(k)
    return TrackSet(
        rng.normal(size=(k, 2)) * 20,
        np.tile(np.eye(2) * 0.5, (k, 1, 1)) if cov is None else np.tile(cov, (k, 1, 1)),
        rng.normal(size=(k, 2)),
        np.ones((k, 2)) * 4.5,
        rng.normal(size=k),
        rng.random(k),
    )


def hostile(rep: SensingReport, kind: str) -> SensingReport:
    t = rep.tracks
    if kind == "cov-1e300":
        return rep.with_tracks(replace(t, covariance=t.covariance * 1e300))
    if kind == "negative-cov":
        return rep.with_tracks(replace(t, covariance=-t.covariance))
    if kind == "asymmetric-cov":
        c = t.covariance.copy()
        c[:, 0, 1] += 0.3
        return rep.with_tracks(replace(t, covariance=c))
    if kind == "nan":
        p = t.position.copy()
        p[0, 0] = np.nan
        return rep.with_tracks(replace(t, position=p))
    if kind == "inf-pose":
        return replace(rep, pose=np.array([np.inf, 0.0, 0.0]))
    if kind == "far-away":
        return rep.with_tracks(replace(t, position=t.position + 1e7))
    if kind == "400-tracks":
        return rep.with_tracks(_tracks(400))
    if kind == "4096-tracks":
        return rep.with_tracks(_tracks(4096))
    raise AssertionError(kind)


KINDS = [
    "cov-1e300",
    "negative-cov",
    "asymmetric-cov",
    "nan",
    "inf-pose",
    "far-away",
    "400-tracks",
    "4096-tracks",
]


@pytest.mark.parametrize("kind", KINDS)
def test_validator_names_the_field(kind):
    v = ReportValidator(roster())
    rep = make_reports(["cav_1"], 0, np.random.default_rng(0))["cav_1"]
    assert v.problem(rep) is None
    why = v.problem(hostile(rep, kind))
    field = {"inf-pose": "pose", "400-tracks": "tracks", "4096-tracks": "tracks"}.get(
        kind, "tracks."
    )
    assert why is not None and why.startswith(field), why


def test_limits_are_configurable_and_checked():
    rep = make_reports(["cav_1"], 0, np.random.default_rng(0))["cav_1"].with_tracks(_tracks(10))
    assert ReportValidator(roster(), ReportLimits(max_tracks=10)).problem(rep) is None
    assert ReportValidator(roster(), ReportLimits(max_tracks=9)).problem(rep).startswith("tracks")
    with pytest.raises(ConfigError) as exc:
        ReportLimits(max_tracks=-1)
    assert exc.value.field == "limits.max_tracks"
    with pytest.raises(ConfigError) as exc:
        ReportLimits(extent_m=float("nan"))
    assert exc.value.field == "limits.extent_m"


@pytest.mark.parametrize("kind", KINDS)
def test_hostile_report_rejects_its_sender_only(kind):
    sc = Scenario(k=2)
    sc.step(0)
    reps = make_reports(sc.names, 1, sc.data, 2)
    reps["cav_1"] = hostile(reps["cav_1"], kind)
    out = sc.proto.run_round(1, 1.0, reps)  # NaN raised ProtocolError, 1e300 crashed JPDA
    assert out.rejected == {"cav_1": "invalid-report"}
    assert set(out.agreed) == set(sc.names) - {"cav_1"}
    assert any("invalid-report" in e for e in out.evidence["cav_1"])


@dataclass
class ResignHostile(Fault, TransmitHooks):
    """Puts a hostile report on the wire, signed with its own key (it holds the key)."""

    stage = Stage.TRANSMIT
    kind: str = "cov-1e300"

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] != 1:
            return packet
        msg = decode(packet)
        return history.reseal(replace(msg, report=hostile(msg.report, self.kind)))


@pytest.mark.parametrize("kind", ["cov-1e300", "negative-cov", "far-away", "400-tracks"])
def test_hostile_contents_on_the_wire_are_rejected(kind):
    sc = Scenario(k=2)
    f = ResignHostile("X", ("cis_1",), 0.0, 0.0, kind=kind)
    out = sc.step(0, (f,))
    assert out.rejected == {"cis_1": "invalid-report"}
    assert set(out.agreed) == set(sc.names) - {"cis_1"}


@dataclass
class HostileReportFault(Fault):
    """A report-stage fault that makes the target's report hostile."""

    stage = Stage.REPORT
    kind: str = "nan"

    def tamper_report(self, report, rng, context):
        return hostile(report, self.kind)


@pytest.mark.parametrize("defense", ["conclave", "trupercept"])
@pytest.mark.parametrize("kind", ["nan", "cov-1e300", "negative-cov", "4096-tracks"])
def test_env_step_never_raises_on_hostile_contents(small_bank, defense, kind):
    f = HostileReportFault("X", ("cav_1",), 1.0, 0.0, kind=kind)
    env = conclave_env.parallel_env(
        info_level="full", bank=small_bank, max_rounds=3, defense=defense, faults=[f]
    )
    env.reset(seed=0)
    for i in range(2):
        _, _, _, _, infos = env.step({})
        assert infos["cav_1"]["status"] == "rejected"
        # revoked for the rest of the epoch after the first offence (CONClave's RSU)
        expect = ("invalid-report",) if i == 0 or defense != "conclave" else ("revoked",)
        assert infos["cav_1"]["reason"] in expect, infos["cav_1"]["reason"]
        assert all(infos[a]["status"] != "rejected" for a in env.agents if a != "cav_1")


@pytest.mark.parametrize("kind", [None, *KINDS])
def test_batch_check_equals_report_by_report(kind):
    """The one-pass check of a round's reports never passes what the per-report check fails."""
    v = ReportValidator(roster(), ReportLimits(max_tracks=500))
    reps = make_reports([p.name for p in roster()], 0, np.random.default_rng(2))
    if kind is not None:
        reps["cis_0"] = hostile(reps["cis_0"], kind)
    expect = {n: v.problem(r) for n, r in reps.items() if v.problem(r) is not None}
    assert v.problems(reps) == expect
    assert (kind is None) == (expect == {}) or kind == "400-tracks"


def test_batch_check_takes_round_off_asymmetry_as_the_per_report_check_does():
    """Covariances from a filter are symmetric only up to round-off (1e-17 here, as the env's
    trackers produce them): the one-pass check accepts them, as ``problem`` does, instead of
    falling back to checking report by report; a real asymmetry still fails both."""
    v = ReportValidator(roster())
    reps = make_reports([p.name for p in roster()], 0, np.random.default_rng(3))
    t = reps["cis_0"].tracks
    cov = t.covariance.copy()
    cov[:, 0, 1] += 5e-17
    reps["cis_0"] = reps["cis_0"].with_tracks(replace(t, covariance=cov))
    assert v.problem(reps["cis_0"]) is None
    assert v._all_fine(reps)
    assert v.problems(reps) == {}
    cov[:, 0, 1] += 1e-3
    reps["cis_0"] = reps["cis_0"].with_tracks(replace(t, covariance=cov))
    assert not v._all_fine(reps)
    assert v.problems(reps) == {"cis_0": "tracks.covariance: not symmetric"}


@dataclass
class OverflowFault(Fault):
    """Finite positions whose sum overflows, or infinities of both signs in the covariances."""

    stage = Stage.REPORT
    kind: str = "overflow"

    def tamper_report(self, report, rng, context):
        t = report.tracks
        if self.kind == "overflow":
            return report.with_tracks(replace(t, position=np.full_like(t.position, 1e308)))
        cov = t.covariance.copy()
        cov[:, 0, 0], cov[:, 1, 1] = np.inf, -np.inf
        return report.with_tracks(replace(t, covariance=cov))


@pytest.mark.parametrize("defense", ["conclave", "trupercept"])
@pytest.mark.parametrize("kind", ["overflow", "inf-minus-inf"])
def test_hostile_contents_warn_of_nothing(small_bank, defense, kind):
    """Overflow in the checks is the verdict, not a RuntimeWarning: under ``-W error`` (a
    user's pytest setting) a warning would be an exception out of env.step."""
    import warnings

    f = OverflowFault("X", ("cav_1",), 1.0, 0.0, kind=kind)
    env = conclave_env.parallel_env(
        info_level="full", bank=small_bank, max_rounds=3, defense=defense, faults=[f]
    )
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for _ in range(2):
            _, _, _, _, infos = env.step({})
            assert infos["cav_1"]["status"] == "rejected"
