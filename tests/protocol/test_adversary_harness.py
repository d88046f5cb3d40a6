"""Hypothesis: insiders composing strategies from the harness (tests/protocol/adversary.py)
over channels within the timing model keep agreement and validity and never get an honest
participant blamed; beyond the model nothing raises, no honest participant is rejected, and
the outcome says "disagreed" whenever views differ."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from conclave_env.protocol import T_POLICIES, ChannelConfig, default_t
from tests.protocol.adversary import STRATEGIES, Insider, within_bound_channel
from tests.protocol.conftest import Scenario, make_reports

ROUNDS = 2


def _play(sc: Scenario, insiders: list[str], strategies: tuple[str, ...], seed: int):
    fault = Insider("I", tuple(insiders), 0.0, 0.0, strategies=strategies, seed=seed)
    for r in range(ROUNDS):
        reps = make_reports(sc.names, r, sc.data, 2)
        yield r, reps, sc.proto.run_round(r, float(r), reps, (fault,))


def _status_says_so(out) -> None:
    judged = [q for q in out.views if q not in out.rejected]
    same = len({out.views[q] for q in judged}) == 1
    assert out.status == ("agreed" if same else "disagreed")


@st.composite
def _setting(draw, within: bool, cavs=(4, 5), policies=T_POLICIES):
    # n = 6 (t = 1) or 7 (t = 1 by default, 2 with "max"), with the two CISs
    cavs = draw(st.sampled_from(cavs))
    names = [f"cav_{i}" for i in range(cavs)] + ["cis_0", "cis_1"]
    policy = draw(st.sampled_from(policies))
    t = default_t(len(names), policy)  # None: the default, "one-step"
    count = draw(st.integers(1, t) if within else st.integers(t + 1, t + 2))
    # half the time the insiders are kings (the king order is public: index = phase)
    pool = names[: t + 1] if draw(st.booleans()) and count <= t + 1 else names
    insiders = draw(st.lists(st.sampled_from(pool), min_size=count, max_size=count, unique=True))
    strategies = tuple(
        draw(st.lists(st.sampled_from(sorted(STRATEGIES)), min_size=1, max_size=4, unique=True))
    )
    if "undecided" not in strategies and draw(st.booleans()):
        strategies = ("undecided", *strategies)  # every slot to phase king
    honest = [q for q in names if q not in insiders]
    loss = draw(st.sampled_from([0.0, 0.05, 0.1, 0.2]))
    slow = tuple(draw(st.lists(st.sampled_from(honest), min_size=2, max_size=2, unique=True)))
    delays = {
        (a, b): draw(st.sampled_from([0.0, 0.03, 0.2]))
        for a in insiders
        for b in draw(st.lists(st.sampled_from(honest), max_size=2, unique=True))
    }
    if within:
        cc = within_bound_channel(loss, slow, draw(st.floats(0.0, 0.05)), delays)
    else:
        beyond = draw(st.sampled_from(["slow-link", "no-retransmission", "more-insiders"]))
        if beyond == "slow-link":
            cc = ChannelConfig(loss=loss, links={slow: (draw(st.floats(0.05, 0.2)), loss)})
        elif beyond == "no-retransmission":
            cc = ChannelConfig(loss=max(loss, 0.1), attempts=1)
        else:
            cc = within_bound_channel(loss, slow, 0.04, delays)
    return cavs, policy, insiders, strategies, cc


@settings(max_examples=25, deadline=None)
@given(_setting(within=True), st.integers(0, 2**31))
def test_within_the_model_agreement_validity_and_no_honest_blame(setting, seed):
    _within_the_model(setting, seed)


@settings(max_examples=20, deadline=None)
@given(_setting(within=True, cavs=(9, 10), policies=(None,)), st.integers(0, 2**31))
def test_within_the_default_bound_at_n11_and_n12_two_insiders_change_nothing(setting, seed):
    """n = 11, 12 under the default one-step bound (t = 2): up to two insiders, kings or not,
    with every strategy; agreement, validity and no honest blame as at n = 6."""
    _within_the_model(setting, seed)


def _within_the_model(setting, seed):
    cavs, policy, insiders, strategies, cc = setting
    sc = Scenario(cavs, 2, seed=seed % 1000, k=2, channel_config=cc, t=policy)
    assert cc.within_bound(tuple(sc.names) + ("rsu_0",)) or any(a in insiders for a, _ in cc.links)
    honest = [q for q in sc.names if q not in insiders]
    for r, reps, out in _play(sc, insiders, strategies, seed):
        assert set(out.rejected) <= set(insiders), (r, out.rejected, out.evidence)
        assert len({out.views[q] for q in honest}) == 1, (r, strategies, insiders)
        _status_says_so(out)
        for s in honest:  # every honest report (all honest accepted it) is agreed, as sent
            assert s in out.agreed and out.agreed[s].equals(reps[s]), (r, s, strategies)
        for s in insiders:  # an insider's slot: its own report or nothing
            assert s not in out.agreed or out.agreed[s].equals(reps[s])
            on_time = all(
                cc.worst_arrival_s(d, p) <= cc.delay_bound_s
                for (a, _), (d, p) in cc.links.items()
                if a == s
            )
            if s not in out.rejected and on_time:
                # every honest participant accepted its report in sensing: validity keeps it
                assert s in out.agreed and out.agreed[s].equals(reps[s]), (r, s, strategies)
        if r == 0 and {"pad", "pad-one"} & set(strategies):
            # padding acts on every echo: the RSU proves it in the round
            assert set(insiders) <= set(out.rejected), (strategies, out.rejected)


@settings(max_examples=8, deadline=None)
@given(_setting(within=False), st.integers(0, 2**31))
def test_beyond_the_model_nothing_raises_and_no_honest_rejection(setting, seed):
    cavs, policy, insiders, strategies, cc = setting
    sc = Scenario(cavs, 2, seed=seed % 1000, k=2, channel_config=cc, t=policy)
    for r, _, out in _play(sc, insiders, strategies, seed):
        assert set(out.rejected) <= set(insiders), (r, out.rejected, out.evidence)
        _status_says_so(out)
