"""Fast paths are bitwise identical to the reference path (issue 12's rule).

Each (defense, case) episode's digest (tests/regression/equivalence.py) must equal the one
recorded on the reference code: every fault E1-E14, fault-free, random attack actions (the
counterfactual reward's path), and one live highway-env episode.
"""

from __future__ import annotations

import pytest

from tests.regression import equivalence as eq


@pytest.mark.parametrize("defense", eq.DEFENSES)
def test_episodes_bitwise_identical_to_the_reference(small_bank, defense):
    want = eq.load()
    changed = [
        case
        for case in eq.CASES
        if eq.episode_digest(small_bank, defense, case) != want[f"{defense}/{case}"]
    ]
    assert not changed, f"{defense}: outputs changed for {changed}"


def test_live_episode_bitwise_identical_to_the_reference():
    assert eq.episode_digest(None, "conclave", "E6") == eq.load()["live/conclave/E6"]


def test_digest_sees_one_ulp():
    """The digest is not blind: one ulp in a float, or in one array element, changes its input."""
    import numpy as np

    x = np.linspace(0.0, 1.0, 5)
    y = x.copy()
    y[3] = np.nextafter(y[3], 2.0)
    assert eq._jsonable(x) != eq._jsonable(y)
    assert eq._jsonable({"t": 0.1}) != eq._jsonable({"t": float(np.nextafter(0.1, 1.0))})


def test_digest_depends_on_the_episode(small_bank):
    a = eq.episode_digest(small_bank, "plain", "fault-free")
    assert a == eq.episode_digest(small_bank, "plain", "fault-free")
    assert a != eq.episode_digest(small_bank, "plain", "E6")
