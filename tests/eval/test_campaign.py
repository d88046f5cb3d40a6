"""Campaigns end to end: schema, resume after SIGKILL, worker-count independence, CLI, bad specs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conclave_env.errors import ConfigError
from eval.campaign import run_campaign
from eval.spec import CampaignSpec
from eval.store import COLUMNS, load_rows, load_traces

ROOT = Path(__file__).resolve().parents[2]


def tiny_spec(**kw) -> CampaignSpec:
    args = dict(
        faults=["E2", "E10"],
        defenses=["conclave", "trupercept"],
        runs=1,
        severities={"E2": [5.0], "E10": [1.0]},
        start_range=(40, 45),
    )
    args.update(kw)
    return CampaignSpec.create("quick", **args)


def count_calls(monkeypatch, cls, name: str) -> list:
    """Wrap ``cls.name`` so that each call appends to the returned list (then runs it)."""
    calls: list = []
    original = getattr(cls, name)

    def counting(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cls, name, counting)
    return calls


def comparable(folder: Path) -> list[dict]:
    rows = load_rows(folder)
    for r in rows:
        r.pop("wall_s")
    return sorted(rows, key=lambda r: r["test_id"])


@pytest.fixture(scope="module")
def reference(small_bank, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref")
    run_campaign(tiny_spec(), out, workers=1, bank=small_bank, progress=False)
    return out


def test_summary_schema(reference):
    summary = json.loads((reference / "summary.json").read_text())
    assert set(summary) >= {"defenses", "config"}
    assert list(summary["defenses"]) == ["conclave", "trupercept"]
    keys = {"tests", "detected", "detection_rate", "mttd_s", "rmse_m"}
    for d in summary["defenses"].values():
        assert set(d) >= {"classes", "faults", "false_alarm_rate"}
        assert set(d["classes"]) == {"sensor_extrinsics", "communication"}
        for block in [*d["classes"].values(), *d["faults"].values()]:
            assert keys <= set(block)
            assert block["tests"] == 1
    conclave = summary["defenses"]["conclave"]
    assert conclave["faults"]["E10"]["detected"] == 1  # rejected by the protocol
    assert conclave["faults"]["E10"]["mttd_s"] <= 2.0
    assert summary["defenses"]["trupercept"]["faults"]["E10"]["detected"] == 0  # it trusts the wire
    for name in (
        "report.md",
        "ttd_per_fault.png",
        "detection_vs_severity.png",
        "trust_traces.png",
        "threshold_sweep.png",
    ):
        assert (reference / name).stat().st_size > 0
    header = (reference / "results.csv").read_text().splitlines()[0].split(",")
    assert header == COLUMNS


@pytest.mark.slow
def test_two_workers_equal_one(reference, small_bank, tmp_path):
    run_campaign(tiny_spec(), tmp_path, workers=2, bank=small_bank, progress=False)
    assert comparable(tmp_path) == comparable(reference)


@pytest.mark.slow
def test_resume_after_sigkill_equals_uninterrupted(reference, small_bank, tmp_path):
    code = (
        f"import sys; sys.path.insert(0, {str(ROOT)!r})\n"
        "from tests.eval.test_campaign import tiny_spec\n"
        "from eval.campaign import run_campaign\n"
        f"run_campaign(tiny_spec(), {str(tmp_path)!r}, workers=1, bank={str(small_bank)!r}, "
        "progress=False)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT)
    deadline = time.time() + 120
    results = tmp_path / "results.csv"
    while time.time() < deadline and proc.poll() is None:
        if results.exists() and len(results.read_text().splitlines()) >= 2:
            break
        time.sleep(0.05)
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with open(results, "a") as fh:
        fh.write("conclave/E2/5/0,conclave,E2,sens")  # what a kill mid-write leaves
    before = len(load_rows(tmp_path))
    assert before < len(comparable(reference))
    run_campaign(tiny_spec(), tmp_path, workers=1, bank=small_bank, resume=True, progress=False)
    after = comparable(tmp_path)
    assert after == comparable(reference)
    assert len({r["test_id"] for r in after}) == len(after)  # nothing duplicated
    traces = [t["test_id"] for t in load_traces(tmp_path)]
    assert traces and len(set(traces)) == len(traces)  # no trace written twice either
    assert sorted(traces) == sorted(t["test_id"] for t in load_traces(reference))


@pytest.mark.slow
def test_results_do_not_depend_on_chunk_size(reference, small_bank, tmp_path, monkeypatch):
    """One test per warm-up (chunks of 1) gives the same rows as the shared warm-up."""
    import eval.campaign as campaign

    original = campaign.groups_of
    monkeypatch.setattr(campaign, "groups_of", lambda tests, workers=1: original(tests, 1))
    assert len(campaign.groups_of(tiny_spec().tests())) == len(tiny_spec().tests())
    run_campaign(tiny_spec(), tmp_path, workers=1, bank=small_bank, progress=False)
    assert comparable(tmp_path) == comparable(reference)


def test_groups_share_one_warm_up_per_run_unless_workers_would_idle():
    """Paper-sized campaigns make one unit per run (every defense of it); small ones split
    each (defense, run) for the workers."""
    from eval.campaign import groups_of

    spec = CampaignSpec.create(protocol="paper", defenses=["conclave", "trupercept"])
    tests = spec.tests()
    whole = groups_of(tests, workers=2)
    assert len(whole) == spec.runs  # one unit per run, one warm-up per (defense, run) in it
    assert sorted(t.test_id for g in whole for t in g) == sorted(t.test_id for t in tests)
    assert all(len({t.run for t in g}) == 1 for g in whole)
    assert all({t.defense for t in g} == {"conclave", "trupercept"} for g in whole)
    assert len(groups_of(tests, workers=6)) == 2 * spec.runs  # 10 runs < 12: (defense, run)
    few = [t for t in tests if t.run == 0 and t.defense == "conclave"]
    split = groups_of(few, workers=2)
    assert len(split) == 4  # 2 units per worker
    assert sorted(t.test_id for g in split for t in g) == sorted(t.test_id for t in few)
    sizes = [len(g) for g in split]
    assert max(sizes) - min(sizes) <= 1 and sizes == sorted(sizes, reverse=True)
    assert len(groups_of(few, chunk=1)) == len(few)


@pytest.mark.slow
def test_deepcopy_fallback_gives_the_same_results(reference, small_bank, tmp_path, monkeypatch):
    """A defense that cannot be copied repeats the warm-up: same seed, same rows."""
    from conclave_env.env.parallel import ConclaveParallelEnv

    calls = []

    def refuse(env):
        calls.append(type(env).__name__)
        raise TypeError("cannot copy")

    monkeypatch.setattr(ConclaveParallelEnv, "copy", refuse)
    run_campaign(tiny_spec(), tmp_path, workers=1, bank=small_bank, progress=False)
    assert calls  # the fallback was taken
    assert comparable(tmp_path) == comparable(reference)


@pytest.mark.slow
def test_campaign_with_several_targets(small_bank, tmp_path):
    """E10 at N = 2 blocks two CAVs: both are targets, and both must be detected."""
    spec = tiny_spec(faults=["E10"], defenses=["conclave"], severities={"E10": [2.0]})
    run_campaign(spec, tmp_path, workers=1, bank=small_bank, progress=False)
    row = next(r for r in load_rows(tmp_path) if r["fault"] == "E10")
    targets = row["targets"].split()
    assert len(targets) == 2 and len(set(targets)) == 2
    assert row["detected"] == "1" and row["detected_by"] == "protocol"
    assert row["honest"] == "4" and row["false_alarms"] == "0"


@pytest.mark.slow
def test_too_short_bank_is_refused_before_work(tmp_path):
    from conclave_env.scene.bank import BankSpec, record_bank

    bank = record_bank(BankSpec(scenes=1, duration_s=30.0), tmp_path / "bank", show_progress=False)
    with pytest.raises(ConfigError) as err:
        run_campaign(tiny_spec(), tmp_path / "out", workers=1, bank=bank, progress=False)
    assert err.value.field == "bank" and "30 s" in str(err.value)
    assert not (tmp_path / "out" / "results.csv").exists()  # nothing written


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_bad_worker_counts_are_refused(small_bank, tmp_path, workers):
    with pytest.raises(ConfigError) as err:
        run_campaign(tiny_spec(), tmp_path, workers=workers, bank=small_bank, progress=False)
    assert err.value.field == "workers"


def test_refuses_to_mix_campaigns(reference, small_bank):
    with pytest.raises(ConfigError.__mro__[1]):  # ConclaveError
        run_campaign(tiny_spec(), reference, workers=1, bank=small_bank, progress=False)
    with pytest.raises(ConfigError.__mro__[1], match="another campaign"):
        run_campaign(
            tiny_spec(seed=5), reference, workers=1, bank=small_bank, resume=True, progress=False
        )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"faults": ["E99"]}, "faults"),
        ({"faults": []}, "faults"),
        ({"defenses": []}, "defenses"),
        ({"defenses": ["magic"]}, "defenses"),
        ({"severities": {"E2": [45.0]}}, "severities"),
        ({"severities": {"E7": [10.0]}}, "severities"),  # E7 is not in the campaign
        ({"runs": 0}, "runs"),
        ({"protocol": "slow"}, "protocol"),
    ],
)
def test_bad_specs_fail_before_work(kwargs, field):
    args = {"faults": ["E2"], **kwargs}
    protocol = args.pop("protocol", "quick")
    with pytest.raises(ConfigError) as err:
        CampaignSpec.create(protocol, **args)
    assert err.value.field == field


def test_paper_protocol_has_1100_tests_per_defense():
    spec = CampaignSpec.create("paper", defenses=["conclave", "trupercept"])
    tests = [t for t in spec.tests() if t.fault != "none"]
    assert len(tests) == 2200
    # every defense faces the same scenes, seeds, targets and fault schedules
    per_defense = {}
    for t in tests:
        per_defense.setdefault(t.defense, []).append(
            (t.fault, t.severity, t.run, t.seed, t.start, t.targets)
        )
    assert per_defense["conclave"] == per_defense["trupercept"]
    assert all(120 <= t.start <= 540 for t in tests)


@pytest.mark.slow
def test_cli_tiny_campaign(small_bank, tmp_path):
    out = tmp_path / "cli"
    cmd = [
        sys.executable,
        "-m",
        "conclave_cli",
        "eval",
        "--faults",
        "E10",
        "--defenses",
        "conclave,trupercept",
        "--runs",
        "1",
        "--severities",
        "E10=1",
        "--out",
        str(out),
        "--bank",
        str(small_bank),
        "--workers",
        "1",
    ]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # the quick protocol's starts (120-150 s) + 60 s fit the 215 s test bank
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "communication" in done.stdout and "report:" in done.stdout
    assert (out / "report.md").exists()
    bad = subprocess.run(
        cmd[:3] + ["eval", "--faults", "E99"], capture_output=True, text=True, env=env
    )
    assert bad.returncode == 2 and "faults" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_ray_backend_equals_local(reference, small_bank, tmp_path):
    ray = pytest.importorskip("ray")
    try:
        run_campaign(tiny_spec(), tmp_path, backend="ray", bank=small_bank, progress=False)
    finally:
        ray.shutdown()
    assert comparable(tmp_path) == comparable(reference)


def test_backend_arguments_checked(small_bank, tmp_path):
    with pytest.raises(ConfigError, match="backend"):
        run_campaign(tiny_spec(), tmp_path, backend="slurm", bank=small_bank, progress=False)
    with pytest.raises(ConfigError, match="address"):
        run_campaign(tiny_spec(), tmp_path, address="ray://x:1", bank=small_bank, progress=False)


def test_scenario_reaches_every_test_and_bad_keys_are_refused(small_bank):
    """``scenario`` builds each test's env with the preset and sensing asked for; a default
    scenario leaves the spec's JSON (so its fingerprint) as it was; bad keys name the field."""
    from eval.runner import _warm_up

    spec = tiny_spec(start_range=(3, 3))
    paper = CampaignSpec.create(
        faults=["E2"],
        defenses=["conclave"],
        runs=1,
        start_range=(3, 3),
        scenario={"preset": "paper", "sensing": "ideal"},
    )
    env, trace, _ = _warm_up(paper, "conclave", 0, 3.0, small_bank, 5)
    assert (env.config.preset, env.config.sensing) == ("paper", "ideal")
    assert env.defense.trust.participants[0].sensors[0].range_m == 100.0  # the paper camera
    env.close()
    env, _, _ = _warm_up(spec, "conclave", 0, 3.0, small_bank, 5)
    assert (env.config.preset, env.config.sensing) == ("full", "imperfect")
    env.close()
    same = tiny_spec(scenario={"preset": "full", "sensing": "imperfect"})
    assert same.to_json() == tiny_spec().to_json() and "scenario" not in same.to_json()
    assert paper.to_json()["scenario"] == {"preset": "paper", "sensing": "ideal"}
    with pytest.raises(ConfigError) as err:
        tiny_spec(scenario={"preset": "tenth"})
    assert err.value.field == "preset"
    with pytest.raises(ConfigError) as err:
        tiny_spec(scenario={"n_cavs": 8})
    assert err.value.field == "scenario"


@pytest.mark.parametrize("defense", ["conclave", "trupercept"])
def test_test_copies_fork_the_defense_and_share_the_bank(small_bank, defense):
    """A test's copy of the warmed-up environment (``env.copy()``) shares the loaded bank and
    the defense's fork-shared parts, and steps exactly as a plain deep copy does; the trace's
    copy is independent of the original."""
    import copy

    import numpy as np

    from conclave_env.scene.bank import SceneBank
    from eval.runner import _step, _warm_up

    bank = SceneBank(small_bank)
    env, trace, zeros = _warm_up(tiny_spec(), defense, 3, 30.0, bank, 60)
    fast, deep = env.copy(), copy.deepcopy(env)
    assert fast.unwrapped._bank() is bank and deep.unwrapped._bank() is not bank
    assert fast.defense.participants is env.defense.participants
    assert deep.defense.participants is not env.defense.participants
    t_fast, t_deep = trace.copy(), copy.deepcopy(trace)
    for _ in range(8):
        _step(fast, t_fast, zeros)
        _step(deep, t_deep, zeros)
    for name in ("times", "scores", "rejected", "rmse", "ghosts", "missed", "excluded"):
        assert getattr(t_fast, name) == getattr(t_deep, name), name
    assert np.array_equal(t_fast.rmse_no_trust, t_deep.rmse_no_trust, equal_nan=True)
    assert len(t_fast.times) == len(trace.times) + 8  # the original trace is left as it was
    assert all(len(v) == len(trace.times) for v in trace.scores.values())


@pytest.mark.slow
def test_one_unit_per_run_shares_the_no_trust_fusion(reference, small_bank, monkeypatch):
    """Both defenses' tests of a run in one unit (what paper-sized campaigns run) give the rows
    of one unit per defense, while TruPercept's no-trust fusion of the reports CONClave agreed
    on too is read from the unit's cache instead of fused again."""
    import csv
    import io

    from conclave_env.defense.trust_base import NoTrust
    from eval.runner import iter_group

    calls = count_calls(monkeypatch, NoTrust, "score")
    spec = tiny_spec()
    rows = [row for row, _ in iter_group(spec, spec.tests(), small_bank)]
    buf = io.StringIO()  # the rows as results.csv holds them
    writer = csv.DictWriter(buf, COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    got = list(csv.DictReader(io.StringIO(buf.getvalue())))
    for r in got:
        r.pop("wall_s")
    assert sorted(got, key=lambda r: r["test_id"]) == comparable(reference)
    rounds = sum(1 for r in rows if r["defense"] == "conclave") * 60 + 45
    assert len(calls) < 1.3 * rounds  # about one defense's worth, not two


@pytest.mark.slow
def test_one_unit_per_run_senses_each_round_once_for_both_defenses(small_bank, monkeypatch):
    """A unit of both defenses' tests takes them in turn and shares one SensingMemo: each
    test's rounds are sensed once, not once per defense (the rows are the reference's: the
    test above runs the same unit)."""
    from conclave_env.sensing.pipeline import SensingPipeline
    from eval.runner import iter_group

    calls = count_calls(monkeypatch, SensingPipeline, "_run")
    spec = tiny_spec()
    rows = [row for row, _ in iter_group(spec, spec.tests(), small_bank)]
    assert [r["defense"] for r in rows[:2]] == ["conclave", "trupercept"]  # taken in turn
    shared = len(calls)
    calls.clear()
    for d in spec.defenses:  # one unit per defense: nothing to share across defenses
        list(iter_group(spec, [t for t in spec.tests() if t.defense == d], small_bank))
    assert 0 < shared <= 0.55 * len(calls)


@pytest.mark.slow
def test_a_unit_gives_the_rows_it_gives_without_the_sensing_memo(small_bank, monkeypatch):
    """The whole campaign path against sensing every round: a unit of both defenses (tests in
    turn, one SensingMemo; E4 draws from the stream, E10 acts after sensing) gives the rows the
    same unit gives with the memo never hit."""
    from conclave_env.sensing.memo import SensingMemo
    from eval.runner import iter_group

    spec = tiny_spec(faults=["E4", "E10"], severities={"E4": [0.5], "E10": [1.0]})

    def rows() -> list[dict]:
        out = [dict(row) for row, _ in iter_group(spec, spec.tests(), small_bank)]
        for r in out:
            r.pop("wall_s")
        return sorted(out, key=lambda r: r["test_id"])

    shared = rows()
    monkeypatch.setattr(SensingMemo, "get", lambda self, key: None)
    assert repr(rows()) == repr(shared)  # repr: NaN cells compare equal
    assert any(r["fault"] == "E4" for r in shared)
