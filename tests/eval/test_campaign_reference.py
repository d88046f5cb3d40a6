"""Every campaign row equals the row of its test played the plain way.

The campaign (eval/campaign.py, eval/runner.py) takes fast paths: one warm-up per (defense,
run) copied for each test (``ConclaveParallelEnv.copy``, ``Trace.copy``), a ``SensingMemo``
shared by every copy of a unit (both defenses of a run), a ``TrustMemo`` per (defense, run),
the ``SharedRounds`` caches of validated and flattened read-only reports, and the ``ShadowCache``
of the no-trust fusion. The reference here takes none: for each test, a fresh
``ConclaveParallelEnv`` with the test's fault given to its constructor, reset with the test's
seed and stepped round by round (``step``, observations built) to the campaign's end time, its
reports never read-only (so no ``SharedRounds`` entry is made or read), and "RMSE without
trust" from a fresh ``NoTrust`` fed a copy of each round's agreed reports. Its row is built by
the campaign's own row function (``eval.runner._evaluate``, reachable without the runner) from
a ``Trace`` filled by ``Trace.record``, the campaign's mapping of infos to trace fields (no
fast path). Every field but the wall-clock one must be equal, exactly.

The campaign once set a test's fault after the round ending at the fault start was sensed, so
sensing-stage faults (E1-E5, E7, E8) missed the first round they act on (eval/detection.py: "a
fault with start S acts on the round that ends at S"); these tests found it.
"""

from __future__ import annotations

import csv
import dataclasses
import io
from collections import Counter

import numpy as np
import pytest

import attacks
from conclave_env.defense.history import TrustMemo
from conclave_env.defense.trust_base import NoTrust
from conclave_env.env.outcome import picture_error
from conclave_env.env.parallel import ConclaveParallelEnv
from conclave_env.report import SharedRounds
from conclave_env.sensing.memo import SensingMemo
from eval import runner
from eval.campaign import run_campaign
from eval.runner import Trace, _evaluate
from eval.shadow import ShadowCache
from eval.spec import NO_FAULT, CampaignSpec
from eval.store import COLUMNS, Appender, load_rows
from tests.helpers import honest_actions

FAULTS = [e.fault_id for e in attacks.catalogue()]
DEFENSES = ("conclave", "trupercept")
#: wall-clock time: the only field that may differ
WALL = "wall_s"


def _severities() -> dict[str, list[float]]:
    """The strongest step of each fault (most likely detected); counts at 2 (two targets)."""
    return {
        e.fault_id: [2.0 if e.severity_is_count else float(max(e.steps))]
        for e in attacks.catalogue()
    }


def _spec(start_range: tuple[int, int], window_s: float, runs: int) -> CampaignSpec:
    spec = CampaignSpec.create(
        "quick",
        faults=FAULTS,
        defenses=list(DEFENSES),
        runs=runs,
        severities=_severities(),
        start_range=start_range,
    )
    return dataclasses.replace(spec, window_s=window_s)  # a few rounds after the fault starts


#: fast: a 13-17 s warm-up and 8 rounds from the fault start; 2 runs, so that a campaign on one
#: worker makes one unit per run holding both defenses (their copies share one SensingMemo and
#: one ShadowCache). No trust score exists yet (the protocol and the minimums detect).
FAST = _spec((14, 18), 8.0, 2)
#: slow: a warm-up long enough for both defenses' scores (TruPercept scores nobody before
#: about 50 s here), so the trust rule detects and peak ratios are finite
SLOW = _spec((75, 80), 12.0, 2)


def test_every_registered_fault_is_covered():
    assert {f"E{i}" for i in range(1, 15)} <= set(FAULTS)
    for spec in (FAST, SLOW):
        tests = spec.tests()
        assert {(t.defense, t.fault) for t in tests} == {
            (d, f) for d in DEFENSES for f in (*FAULTS, NO_FAULT)
        }
        assert {t.run for t in tests} == {0, 1}


class _Hits(dict):
    """A dict counting the ``get`` lookups that found something, into ``counter[name]``."""

    def __init__(self, counter: Counter, name: str) -> None:
        super().__init__()
        self.counter, self.name = counter, name

    def get(self, key, default=None):
        out = super().get(key, default)
        self.counter[self.name] += out is not None
        return out


def _campaign(spec: CampaignSpec, bank, folder) -> tuple[dict[str, dict], list[dict], Counter]:
    """Run ``spec`` as ``conclave eval`` does (one worker); (rows as the campaign built them,
    by test id; rows as results.csv holds them; how often each fast path was taken). The
    counting wrappers change no result."""
    built: dict[str, dict] = {}
    taken: Counter = Counter()
    add, sensed, shared, copy = (
        Appender.add,
        SensingMemo.get,
        SharedRounds.get,
        ConclaveParallelEnv.copy,
    )

    def recording(self, row, trace):
        built[row["test_id"]] = dict(row)
        add(self, row, trace)

    def trust_memo():
        memo = TrustMemo()
        memo.outcomes = _Hits(taken, "trust memo")
        return memo

    def shadow_cache():
        cache = ShadowCache()
        cache.results = _Hits(taken, "shadow cache")
        return cache

    def sensed_get(self, key):
        out = sensed(self, key)
        taken["sensing memo"] += out is not None
        return out

    def shared_get(self, key, items):
        out = shared(self, key, items)
        taken["shared rounds"] += out is not None
        return out

    def copying(self):
        taken["env copy"] += 1
        return copy(self)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Appender, "add", recording)
        mp.setattr(runner, "TrustMemo", trust_memo)
        mp.setattr(runner, "ShadowCache", shadow_cache)
        mp.setattr(SensingMemo, "get", sensed_get)
        mp.setattr(SharedRounds, "get", shared_get)
        mp.setattr(ConclaveParallelEnv, "copy", copying)
        run_campaign(spec, folder, workers=1, bank=bank, progress=False)
    return built, load_rows(folder), taken


@pytest.fixture(scope="module")
def fast_campaign(small_bank, tmp_path_factory):
    return _campaign(FAST, small_bank, tmp_path_factory.mktemp("fast"))


@pytest.fixture(scope="module")
def slow_campaign(small_bank, tmp_path_factory):
    return _campaign(SLOW, small_bank, tmp_path_factory.mktemp("slow"))


def plain_row(spec: CampaignSpec, test, bank) -> dict:
    """``test``'s row from one plain episode, its fault given to the constructor (it acts on
    every round ending at or after its start): no copy, no memo, no kept start, no cache."""
    end = test.start - 1.0 + spec.window_s  # the campaign's end of a test (eval/runner.py)
    faults = []
    if test.fault != NO_FAULT:
        faults = [attacks.make(test.fault, list(test.targets), test.severity, test.start)]
    env = ConclaveParallelEnv(
        defense=test.defense,
        faults=faults,
        bank=bank,
        max_rounds=int(np.ceil(end)) + 1,
        info_level="full",
        **spec.scenario,
    )
    env.reset(seed=test.seed)
    zeros = honest_actions(env, env.possible_agents)
    trace = Trace.empty(env.possible_agents, shadow=False)
    no_trust = NoTrust()
    no_trust.reset(env.config.participants(), np.random.default_rng(0))
    while env.agents and (not trace.times or trace.times[-1] < end):
        *_, infos = env.step(zeros)
        trace.record(infos)
        r = env.last_round
        fused = no_trust.score(r.round, r.time, dict(r.agreed)).fused
        trace.rmse_no_trust.append(picture_error(fused, r.truth.position[-1], r.seen).rmse_m)
    # the plain episode really was plain: nothing shared, and its reports stay writable
    assert env._sense_memo is None and env.defense._memo is None
    assert env.last_round.sensing.reports[env.possible_agents[0]].pose.flags.writeable
    row = _evaluate(spec, test, env, trace, env.defense.higher_is_worse)
    env.close()
    return row


def _same(a, b) -> bool:
    """Equal values of the same type; NaN equals NaN."""
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    return type(a) is type(b) and a == b


def _check(spec, campaign, bank, defense: str, fault: str) -> list[dict]:
    """Every run's row of (defense, fault): the campaign's, as built and as stored, equals the
    plain episode's in every field but the wall-clock one."""
    built, stored, _ = campaign
    tests = [t for t in spec.tests() if t.defense == defense and t.fault == fault]
    assert len(tests) == spec.runs
    by_id = {r["test_id"]: r for r in stored}
    rows = []
    for test in tests:
        want = plain_row(spec, test, bank)
        got = built[test.test_id]
        assert set(got) == set(want) | {WALL}
        diff = {k: (got[k], want[k]) for k in want if not _same(got[k], want[k])}
        assert not diff, (test.test_id, diff)
        # and results.csv holds it as written (floats as repr: exact)
        buf = io.StringIO()
        csv.DictWriter(buf, COLUMNS, extrasaction="ignore").writerow({**want, WALL: got[WALL]})
        assert by_id[test.test_id] == next(csv.DictReader(io.StringIO(buf.getvalue()), COLUMNS))
        rows.append(want)
    return rows


#: the default suite checks one fault of each stage (sensing, localization, transmit) and the
#: fault-free test per defense; the rest of the catalogue is marked slow
FAST_FAULTS = ("E1", "E7", "E10", NO_FAULT)
CASES = [
    pytest.param(d, f, marks=() if f in FAST_FAULTS else pytest.mark.slow)
    for d in DEFENSES
    for f in (*FAULTS, NO_FAULT)
]


@pytest.mark.parametrize(("defense", "fault"), CASES)
def test_campaign_row_equals_the_plain_episode(fast_campaign, small_bank, defense, fault):
    rows = _check(FAST, fast_campaign, small_bank, defense, fault)
    for row in rows:
        assert row["targets"] or fault == NO_FAULT
        assert isinstance(row["rmse_m"], float) and isinstance(row["rmse_no_trust_m"], float)
    if defense == "conclave" and fault in ("E10", "E11", "E12", "E13"):
        assert all(r["detected"] and r["detected_by"] == "protocol" for r in rows)


def test_the_fast_campaign_is_not_trivial(fast_campaign):
    """Detections of the protocol and of the minimums, faults that change the picture, and a
    campaign that took every fast path: the comparison above has something to compare."""
    built, _, taken = fast_campaign
    fast_paths = ("env copy", "sensing memo", "trust memo", "shared rounds", "shadow cache")
    assert all(taken[k] > 0 for k in fast_paths), taken
    rows = list(built.values())
    assert len(rows) == len(FAST.tests())
    assert {r["detected_by"] for r in rows} >= {"", "protocol", "minimums"}
    plain = {(r["defense"], r["run"]): r["rmse_m"] for r in rows if r["fault"] == NO_FAULT}
    changed = {r["fault"] for r in rows if r["rmse_m"] != plain[r["defense"], r["run"]]}
    assert len(changed) >= 10


@pytest.mark.slow
@pytest.mark.parametrize(("defense", "fault"), CASES)
def test_campaign_row_equals_the_plain_episode_with_scores(
    slow_campaign, small_bank, defense, fault
):
    _check(SLOW, slow_campaign, small_bank, defense, fault)


@pytest.mark.slow
def test_the_slow_campaign_detects_by_trust(slow_campaign):
    built, _, taken = slow_campaign
    assert taken["sensing memo"] > 0 and taken["trust memo"] > 0, taken
    rows = list(built.values())
    assert "trust" in {r["detected_by"] for r in rows}
    assert any(np.isfinite(r["peak_ratio"]) for r in rows if r["defense"] == "trupercept")
    assert any(np.isfinite(r["peak_ratio"]) for r in rows if r["defense"] == "conclave")
