"""Insiders that give honest participants different inputs: each sends one sensing report to
some honest receivers and another (validly signed) to the rest, and echoes and BA values that
match the split, over links within the timing model. With at most t insiders, honest views
agree and every honest report is agreed as sent, under both fault-bound policies, with the
whole roster present or with honest participants absent (the round's n below 5t + 1, so the
one-step path is off and agreement rests on phase king with the roster's t)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from conclave_env.protocol import default_t, max_t
from tests.protocol.adversary import Equivocator, worst_case_links
from tests.protocol.conftest import Scenario, make_reports


def play(cavs: int, t, insiders, group_b, mode: str, absent=(), rounds: int = 2, seed: int = 3):
    """Yield (round, outcome, reports, honest present) for ``rounds`` rounds of the attack."""
    names = sorted([f"cav_{i}" for i in range(cavs)] + ["cis_0", "cis_1"])
    honest = [q for q in names if q not in insiders]
    group_a = [q for q in honest if q not in group_b]
    cc = worst_case_links(names, insiders, group_a, group_b)
    sc = Scenario(cavs, 2, seed=seed, k=2, channel_config=cc, t=t)
    fault = Equivocator(
        "E", tuple(insiders), 0.0, 0.0, group_b=frozenset(group_b), mode=mode, seed=seed
    )
    for r in range(rounds):
        reps = make_reports(sc.names, r, sc.data, 2)
        for a in absent:
            reps.pop(a)
        out = sc.proto.run_round(r, float(r), reps, (fault,))
        yield r, out, reps, [q for q in honest if q in reps]


def assert_agreement_and_validity(out, reps, honest, insiders) -> None:
    assert set(out.rejected) <= set(insiders), out.rejected
    assert len({out.views[q] for q in honest}) == 1, (out.status, out.disputed)
    assert out.status == "agreed"
    for s in honest:
        assert s in out.agreed and out.agreed[s].equals(reps[s]), s


def test_kings_splitting_a_round_with_one_honest_absent_keep_the_rosters_fault_bound():
    """Roster 11 (t = 2 by default) with one honest participant absent: the round's n = 10 is
    below 5t + 1, so nobody decides in one step and phase king runs with t = 2, as the roster's
    bound says (a round lowering t to 1 would let the two kings split the honest views)."""
    names = sorted([f"cav_{i}" for i in range(9)] + ["cis_0", "cis_1"])
    insiders, absent = names[:2], [names[-1]]
    honest = [q for q in names if q not in insiders and q not in absent]
    for size in range(3, 8):
        for mode in ("consistent", "cross"):
            group_b = honest[size:]
            for _, out, reps, present in play(9, None, insiders, group_b, mode, absent, rounds=1):
                assert (out.n, out.t, out.roster_t) == (10, 2, 2)
                assert not out.weakly_one_step and out.ba_senders
                assert_agreement_and_validity(out, reps, present, insiders)


@st.composite
def _attack(draw):
    cavs = draw(st.sampled_from([9, 10, 14, 15]))  # n = 11, 12, 16, 17
    policy = draw(st.sampled_from([None, "max"]))
    names = sorted([f"cav_{i}" for i in range(cavs)] + ["cis_0", "cis_1"])
    t = default_t(len(names), policy or "one-step")
    pool = names[: t + 1] if draw(st.booleans()) else names  # half the time the kings
    insiders = draw(st.lists(st.sampled_from(pool), min_size=t, max_size=t, unique=True))
    honest = [q for q in names if q not in insiders]
    group_b = draw(st.lists(st.sampled_from(honest), min_size=1, max_size=len(honest) - 1))
    # honest participants absent, as many (up to 2) as keep the round within the bound: a round
    # lowers its t to floor((n - 1) / 3) where the roster's t would break n > 3t
    room = max(k for k in range(3) if max_t(len(names) - k) >= t)
    absent = draw(st.lists(st.sampled_from(honest), max_size=room, unique=True))
    mode = draw(st.sampled_from(["consistent", "cross", "random"]))
    return cavs, policy, insiders, sorted(set(group_b)), mode, absent


@settings(max_examples=12, deadline=None)
@given(_attack(), st.integers(0, 999))
def test_equivocating_insiders_within_the_bound_change_nothing(attack, seed):
    cavs, policy, insiders, group_b, mode, absent = attack
    for _, out, reps, honest in play(cavs, policy, insiders, group_b, mode, absent, seed=seed):
        assert_agreement_and_validity(out, reps, honest, insiders)
