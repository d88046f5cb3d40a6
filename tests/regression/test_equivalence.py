"""Seeded episodes return what they returned when recorded, on any CPU.

Each (defense, case) episode's record (tests/regression/equivalence.py) must match the stored
one: every fault E1-E14, fault-free, random attack actions (the counterfactual reward's path),
and one live highway-env episode. A record holds the episode's verdicts, counts and other
discrete values exactly (the same on every x86-64 or arm64 CPU: no seeded episode here comes
near a threshold within float noise) and sums of its floats, compared to a relative tolerance
far above the noise of numpy's and OpenBLAS's per-CPU kernels and far below any change of
behaviour (equivalence.py says how both were measured).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from tests.regression import equivalence as eq


def _check(bank, defense: str, cases) -> None:
    want = eq.load()
    changed = {}
    for case in cases:
        key = f"{defense}/{case}"
        diff = eq.mismatches(eq.episode_record(bank, defense, case), want[key], eq.rtol_of(key))
        if diff:
            changed[key] = diff
    assert not changed, f"{defense}: outputs changed: {changed}"


#: one fast case per defense in the default suite: a fault every defense handles differently
FAST_CASE = "E6"


@pytest.mark.parametrize("defense", eq.DEFENSES)
def test_one_faulty_episode_per_defense_as_recorded(small_bank, defense):
    """E6 under each defense: verdicts and counts exactly, float sums to the tolerance."""
    _check(small_bank, defense, [FAST_CASE])


@pytest.mark.slow
@pytest.mark.parametrize("defense", eq.DEFENSES)
def test_every_case_as_recorded(small_bank, defense):
    """Every other case (fault-free, random actions, E1-E14) likewise."""
    _check(small_bank, defense, [c for c in eq.CASES if c != FAST_CASE])


def test_live_episode_as_recorded():
    """Live highway-env traffic, simulated by the CPU that runs the test: likewise."""
    got = eq.episode_record(None, "conclave", "E6")
    assert not eq.mismatches(got, eq.load()[eq.LIVE])


def _record():
    return {
        "rounds": 3,
        "discrete": "ab",
        "changes": {"cav_1": [[0, False, "trusted", None]]},
        "floats": {"reward/cav_1": [0.5, 2.0], "obs/cav_0": [0.0, 0.0]},
    }


def test_record_comparison_sees_each_part():
    """A verdict, a count, a float beyond the tolerance or a new float key is a mismatch;
    a difference within the tolerance is not."""
    want = _record()
    assert eq.mismatches(copy.deepcopy(want), want) == []
    for change in (
        lambda r: r.update(rounds=4),
        lambda r: r.update(discrete="ac"),
        lambda r: r["changes"]["cav_1"].append([5, True, "flagged", "trust"]),
        lambda r: r["floats"]["reward/cav_1"].__setitem__(0, 0.5 + 2.0 * eq.RTOL * 3),
        lambda r: r["floats"]["obs/cav_0"].__setitem__(1, eq.ATOL * 3),
        lambda r: r["floats"].pop("obs/cav_0"),
    ):
        got = copy.deepcopy(want)
        change(got)
        assert eq.mismatches(got, want), got
    near = copy.deepcopy(want)
    near["floats"]["reward/cav_1"] = [0.5 * (1 + 1e-12), 2.0 * (1 - 1e-12)]
    assert eq.mismatches(near, want) == []


def test_record_depends_on_the_episode(small_bank):
    a = eq.episode_record(small_bank, "plain", "fault-free")
    assert eq.mismatches(eq.episode_record(small_bank, "plain", "fault-free"), a) == []
    b = eq.episode_record(small_bank, "plain", "E6")
    assert eq.mismatches(b, a)


def test_float_sums_are_independent_of_order():
    """fsum is exactly rounded: the sum of a permutation is bitwise the same."""
    rec = eq._Record()
    x = np.random.default_rng(0).normal(size=1000) * 10.0 ** np.arange(-8, 12, 0.02)
    rec.floats("a", x)
    rec.floats("b", x[::-1].copy())
    assert rec.result(0)["floats"]["a"] == rec.result(0)["floats"]["b"]
