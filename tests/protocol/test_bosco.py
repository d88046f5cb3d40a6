"""Bosco + phase king: thresholds, and agreement/validity under Byzantine behaviour."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conclave_env.errors import ConfigError
from conclave_env.protocol import BoscoConfig, ConclaveProtocol, bosco_step, default_t, phase_king
from conclave_env.protocol.phase_king import reliable_exchange
from tests.protocol.conftest import roster


def test_thresholds_and_config():
    c = BoscoConfig.make(6, 1)
    assert (c.quorum, c.decide_threshold, c.adopt_threshold) == (5, 5, 3)
    assert c.weakly_one_step and not c.strongly_one_step
    assert BoscoConfig.make(8, 1).strongly_one_step
    assert [default_t(n) for n in (3, 4, 5, 6, 10, 11, 12, 24, 48)] == [0, 1, 1, 1, 1, 2, 2, 4, 9]
    assert [default_t(n, "max") for n in (3, 4, 6, 7, 10, 48)] == [0, 1, 1, 2, 3, 15]
    with pytest.raises(ConfigError) as exc:
        default_t(6, "most")
    assert exc.value.field == "t"
    for n, t in ((3, 1), (6, 2), (9, 3)):
        with pytest.raises(ConfigError) as exc:
            BoscoConfig.make(n, t)
        assert exc.value.field == "t"
    for bad in (-1, "most", 1.0, True):
        with pytest.raises(ConfigError) as exc:
            ConclaveProtocol(t=bad)
        assert exc.value.field == "t"
    with pytest.raises(ConfigError) as exc:
        ConclaveProtocol(t=2).reset(roster(4, 2), np.random.default_rng(0))  # n = 6 <= 3t
    assert exc.value.field == "t"


@given(st.integers(1, 300))
def test_the_default_t_is_single_shot_wherever_a_fault_bound_allows_it(n):
    """The one-step policy: safe (n > 3t), one-step (n > 5t) from n = 6 on, never a smaller t
    than needed, and never above the "max" policy's."""
    t, most = default_t(n), default_t(n, "max")
    assert n > 3 * t and t <= most
    if n >= 6:
        assert n > 5 * t and n <= 5 * (t + 1) and BoscoConfig.make(n).weakly_one_step
    else:
        assert t == most and BoscoConfig.make(n, "max") == BoscoConfig.make(n)


def test_a_large_roster_decides_in_one_step_by_default_and_runs_phase_king_with_t_max():
    """n = 12: the default t = 2 (n > 5t) decides every honest slot in one step; t = "max"
    (3) sends every slot to phase king, with the same agreed reports."""
    from tests.protocol.conftest import make_reports

    runs = {}
    for t in (None, "max"):
        proto = ConclaveProtocol(t=t)
        proto.reset(roster(8, 4), np.random.default_rng(0))
        names = [p.name for p in roster(8, 4)]
        runs[t] = proto.run_round(0, 0.0, make_reports(names, 0, np.random.default_rng(1)))
    one, most = runs[None], runs["max"]
    assert (one.t, one.roster_t, one.weakly_one_step, one.one_step) == (2, 2, True, True)
    assert not one.ba_senders
    assert (most.t, most.weakly_one_step, most.one_step) == (3, False, False)
    assert len(most.ba_senders) == 12
    assert one.status == most.status == "agreed" and set(one.agreed) == set(most.agreed)
    assert all(one.agreed[s].equals(most.agreed[s]) for s in one.agreed)


def test_the_conclave_defense_takes_the_protocols_fault_bound():
    """The registered ``conclave`` factory's ``t``: "max" gives a 12-participant roster t = 3
    (the default 2); an unknown policy is a ConfigError naming ``t``."""
    from conclave_env.defense import DEFENSES

    for t, want in ((None, 2), ("max", 3), (1, 1)):
        defense = DEFENSES.lookup("conclave")(None, t=t)
        defense.reset(roster(8, 4), np.random.default_rng(0))
        assert defense.protocol.roster_t == want
    with pytest.raises(ConfigError) as exc:
        DEFENSES.lookup("conclave")(None, t="bogus")
    assert exc.value.field == "t"


@st.composite
def system(draw):
    n = draw(st.integers(1, 11))
    t = draw(st.integers(0, (n - 1) // 3))
    byz = draw(st.sets(st.integers(0, n - 1), max_size=t))
    k = draw(st.integers(1, 3))  # distinct candidate values
    common = draw(st.booleans())
    v0 = draw(st.integers(0, k - 1))
    inputs = [v0 if common else draw(st.integers(0, k - 1)) for _ in range(n)]
    seed = draw(st.integers(0, 2**32 - 1))
    return n, t, sorted(byz), k, inputs, seed


def run(n, t, byz, k, inputs, seed, senders=3):
    """Bosco step then phase king; Byzantine processes send random values to each receiver."""
    cfg = BoscoConfig.make(n, t)
    rng = np.random.default_rng(seed)
    honest = [i for i in range(n) if i not in byz]
    own = np.tile(np.array(inputs, np.int64)[:, None], (1, senders))
    # per sender column, honest inputs may differ by column: shift some columns
    own = (own + np.arange(senders)[None, :] * (rng.random(senders) < 0.3)) % k
    val = own.copy()
    dec = np.zeros_like(own, bool)
    for q in honest:
        order = rng.permutation(n)[: n - t]  # any n - t senders, in any order
        rows = []
        for p in order:
            rows.append(rng.integers(0, k + 1, senders) if p in byz else own[p])
        val[q], dec[q] = bosco_step(np.stack(rows), own[q], cfg)

    def exchange(phase, step, out):
        recv = np.broadcast_to(out[None], (n, *out.shape)).copy()
        for p in byz:
            recv[:, p, :] = rng.integers(-1, k + 1, (n, out.shape[1]))
        return recv

    final = phase_king(cfg, val, exchange)
    return cfg, honest, own, val, dec, final


@settings(max_examples=400, deadline=None)
@given(system())
def test_bosco_agreement_and_validity(sysm):
    n, t, byz, k, inputs, seed = sysm
    cfg, honest, own, val, dec, final = run(n, t, byz, k, inputs, seed)
    if not honest:
        return
    h = final[honest]
    assert (h == h[0]).all(), "agreement"
    for s in range(own.shape[1]):
        decided = [q for q in honest if dec[q, s]]
        if decided:
            assert (val[decided, s] == val[decided[0], s]).all()
            assert h[0, s] == val[decided[0], s], "a one-step decision is final"
        if (own[honest, s] == own[honest[0], s]).all():
            assert h[0, s] == own[honest[0], s], "validity"
            if cfg.strongly_one_step:
                assert dec[honest, s].all(), "strongly one-step"


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 16), st.integers(0, 5), st.integers(0, 2**32 - 1))
def test_one_step_when_all_honest(n, v, seed):
    t = (n - 1) // 5  # the largest t with n > 5t (weakly one-step)
    cfg = BoscoConfig.make(n, t)
    assert cfg.weakly_one_step
    rng = np.random.default_rng(seed)
    votes = np.full((n, 4), v)
    for q in range(n):
        value, decided = bosco_step(votes[rng.permutation(n)[: n - t]], votes[q], cfg)
        assert decided.all() and (value == v).all()


def test_phase_king_reliable_keeps_unanimous_value():
    cfg = BoscoConfig.make(7, 2)
    x = np.tile(np.array([[3, 0, 5]]), (7, 1))
    assert (phase_king(cfg, x, reliable_exchange) == x).all()
    y = np.arange(21).reshape(7, 3) % 4
    out = phase_king(cfg, y, reliable_exchange)
    assert (out == out[0]).all()


def test_small_rosters_refused_at_reset_and_small_rounds_never_raise():
    with pytest.raises(ConfigError) as exc:
        ConclaveProtocol().reset(roster(2, 1), np.random.default_rng(0))  # tolerates nobody
    assert exc.value.field == "participants"
    ConclaveProtocol(t=0).reset(roster(2, 1), np.random.default_rng(0))  # explicit: allowed
    from tests.protocol.conftest import make_reports

    proto = ConclaveProtocol(t=1)
    proto.reset(roster(4, 2), np.random.default_rng(0))
    reps = make_reports(["cav_0", "cav_1", "cis_0"], 0, np.random.default_rng(1))
    out = proto.run_round(0, 0.0, reps)  # 3 present with t = 1: the round lowers t, no error
    assert (out.t, out.roster_t, out.status) == (0, 1, "agreed")
    assert set(out.agreed) == set(reps)


def test_default_t_at_five_tolerates_one_and_skips_the_one_step_path():
    """t = 1 at n = 5 (with t = 0 one Byzantine non-king could take every honest slot)."""
    proto = ConclaveProtocol()
    proto.reset(roster(3, 2), np.random.default_rng(0))
    from tests.protocol.conftest import make_reports

    names = [p.name for p in roster(3, 2)]
    out = proto.run_round(0, 0.0, make_reports(names, 0, np.random.default_rng(1)))
    assert (out.n, out.t, out.weakly_one_step) == (5, 1, False)
    assert not out.one_step and set(out.ba_senders) == set(names)
    assert set(out.agreed) == set(names) and not out.rejected
