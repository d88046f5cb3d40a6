"""Results kept by the identity of read-only reports (conclave_env/report.py SharedRounds):
validation and the flattening for fusion, shared by the copies of an episode."""

from __future__ import annotations

import numpy as np

import conclave_env
from conclave_env.defense import measurements
from conclave_env.defense.measurements import build_measurements
from conclave_env.report import SharedRounds
from conclave_env.sensing.memo import SensingMemo, freeze_all
from conclave_env.validation import ReportLimits, ReportValidator


def _round(bank):
    env = conclave_env.parallel_env(defense="none", max_rounds=10, bank=bank)
    env.reset(seed=1)
    env.advance({})
    return env, dict(env.unwrapped.pending_round.reports)


def test_only_read_only_reports_are_kept_and_only_the_same_objects_hit(small_bank):
    env, reports = _round(small_bank)
    items = tuple(reports.items())
    cache = SharedRounds(size=2)
    assert cache.key(items) is None  # writable arrays: never kept
    freeze_all(reports)
    key = cache.key(items)
    cache.put(key, items, "result")
    assert cache.get(key, items) == "result"
    # equal contents in other objects: another key, no hit
    copies = {n: r.with_tracks(r.tracks) for n, r in reports.items()}
    freeze_all(copies)
    other = tuple(copies.items())
    assert cache.get(cache.key(other), other) is None
    # bounded: the oldest goes first
    cache.put(cache.key(other), other, "b")
    cache.put(cache.key(other, "ctx"), other, "c")
    assert cache.get(key, items) is None and cache.get(cache.key(other), other) == "b"


def test_a_shared_verdict_is_the_verdict_and_depends_on_the_limits(small_bank):
    env, reports = _round(small_bank)
    participants = env.config.participants()
    name = next(iter(reports))
    bad = reports[name]
    cov = bad.pose_cov.copy()
    cov[0, 0] = -1.0  # not positive definite: refused
    reports[name] = type(bad)(bad.sender, bad.round, bad.time, bad.pose, cov, bad.speed, bad.tracks)
    freeze_all(reports)
    fresh = ReportValidator(participants).problems(reports)
    assert name in fresh
    again = ReportValidator(participants).problems(dict(reports))  # another dict, same objects
    assert again == fresh
    again[name] = "changed"  # the caller's copy: the kept verdict is not written through
    assert ReportValidator(participants).problems(reports) == fresh
    tight = ReportValidator(participants, ReportLimits(max_tracks=0)).problems(reports)
    assert tight != fresh  # other limits: computed again, not shared
    assert len(tight) == sum(len(r.tracks) > 0 for r in reports.values())


def test_flattening_is_shared_across_dicts_of_the_same_read_only_reports(small_bank):
    env, reports = _round(small_bank)
    participants = env.config.participants()
    freeze_all(reports)
    first = build_measurements(reports, participants)
    measurements._LAST[0] = None  # not the one-entry cache: the shared one
    second = build_measurements(dict(reports), participants)
    assert second is first
    writable = {
        n: r.with_tracks(r.tracks.select(np.arange(len(r.tracks)))) for n, r in reports.items()
    }
    measurements._LAST[0] = None
    third = build_measurements(writable, participants)
    assert third is not first
    for field in vars(first):
        assert np.array_equal(getattr(third, field), getattr(first, field), equal_nan=True)


def _alone_and_shared(bank, seed: int, rounds: int, step) -> tuple[dict, dict, SensingMemo]:
    """``step(env, i)`` of round i under conclave and trupercept: each alone, then both
    interleaved with one SensingMemo, as a campaign unit plays its copies of a test."""

    def play(defense, memo):
        env = conclave_env.parallel_env(
            defense=defense, max_rounds=rounds + 2, info_level="full", bank=bank
        )
        env.share_sensing(memo)
        env.reset(seed=seed)
        return env

    alone = {}
    for d in ("conclave", "trupercept"):
        env = play(d, None)
        alone[d] = [step(env, i) for i in range(rounds)]
    memo = SensingMemo()
    envs = {d: play(d, memo) for d in ("conclave", "trupercept")}
    shared = {d: [] for d in envs}
    for i in range(rounds):
        for d, env in envs.items():
            shared[d].append(step(env, i))
    return alone, shared, memo


def test_two_defenses_sharing_a_memo_give_the_rounds_each_gives_alone(small_bank):
    """A campaign unit's copies (a SensingMemo shared by both defenses) against each alone."""
    alone, shared, memo = _alone_and_shared(
        small_bank, 4, 10, lambda env, i: env.advance({})[3]["cav_1"]["trust"]
    )
    assert shared == alone and memo.hits > 0


def test_an_insiders_hostile_reports_under_a_shared_memo_change_no_other_copy(small_bank):
    """cav_1 sends random signed reports (removals, ghosts, shifts, spoofs, replays) in the
    copies sharing a SensingMemo: each copy's verdicts are those it gives alone, so nothing
    an insider sends is read from, or written into, what the copies share."""
    rng = np.random.default_rng(7)
    actions = [rng.uniform(-1, 1, 10).astype(np.float32) for _ in range(10)]

    def trace(env, i):
        infos = env.advance({"cav_1": actions[i]})[3]
        return [(infos[a]["trust"], infos[a]["status"]) for a in sorted(infos)]

    alone, shared, memo = _alone_and_shared(small_bank, 5, len(actions), trace)
    assert shared == alone and memo.hits > 0
