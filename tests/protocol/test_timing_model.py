"""The round under its own timing model: insiders within t cannot split honest views when every
link is within the channel's delay bound, and provable deviations are rejected in the round.

The last-phase-king attack: the king of the last phase votes "undecided" for every slot (so
every slot goes to phase king), omits its step-2 proposal, and as king sends "none" for every
slot. A receiver that misses one honest proposal (a link slower than the BA step's deadline, or
a lost frame) then has n - t - 1 support and takes the king's "none".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from conclave_env.protocol import ChannelConfig, TransmitHooks
from conclave_env.stages import Fault, Stage
from tests.protocol.adversary import Insider
from tests.protocol.conftest import Scenario

#: the last phase king's attack: undecided votes, no step-2 proposal, "none" for every slot
#: as king (the adversary harness's strategies, tests/protocol/adversary.py)
LAST_KING = ("undecided", "omit-proposal", "king-none")


def last_king(insiders) -> Insider:
    return Insider("K", tuple(insiders), 0.0, 0.0, strategies=LAST_KING)


def one_slow_link(delay: float, a: str = "cav_2", b: str = "cav_3", **kw) -> ChannelConfig:
    """One honest link (a -> b) of ``delay`` seconds; every other link the default."""
    return ChannelConfig(links={(a, b): (delay, 0.0)}, **kw)


def play(sc: Scenario, insiders, rounds: int):
    faults = (last_king(insiders),)
    honest = [n for n in sc.names if n not in insiders]
    outs = [sc.step(r, faults) for r in range(rounds)]
    return honest, outs


def assert_holds(sc, honest, outs, insiders):
    # the omitted proposal and the king's "none" are provable: named in the round
    assert outs[0].rejected == dict.fromkeys(insiders, "deviation"), outs[0].evidence
    for r, out in enumerate(outs):
        assert set(out.rejected) <= set(insiders), (r, out.rejected)
        assert len({out.views[q] for q in honest}) == 1, (r, out.views)
        assert out.status == "agreed", r
        for s in honest:
            assert s in out.agreed and out.agreed[s].sender == s, (r, s)


@pytest.mark.parametrize("delay", [0.021, 0.03, 0.045])
def test_last_phase_king_cannot_empty_the_agreement_at_n6(delay):
    sc = Scenario(k=2, channel_config=one_slow_link(delay))
    king = sc.names[1]  # the king of phase 1, the last at t = 1
    honest, outs = play(sc, [king], 6)
    assert_holds(sc, honest, outs, [king])


def test_last_phase_kings_cannot_empty_the_agreement_at_n7():
    sc = Scenario(5, 2, k=2, channel_config=one_slow_link(0.03, "cav_3", "cav_4"), t="max")
    kings = sc.names[1:3]  # t = 2: kings of phases 1 and 2
    honest, outs = play(sc, kings, 6)
    assert_holds(sc, honest, outs, kings)


def _env_rounds(small_bank, faults, rounds: int, delay: float = 0.03):
    import conclave_env
    from conclave_env.defense import Defense
    from conclave_env.protocol import ConclaveProtocol

    proto = ConclaveProtocol(channel_config=one_slow_link(delay))
    defense = Defense(auth="conclave", consensus="bosco", trust="conclave", protocol=proto)
    env = conclave_env.parallel_env(
        info_level="full", bank=small_bank, max_rounds=rounds, defense=defense, faults=faults
    )
    env.reset(seed=2)
    out = []
    for _ in range(rounds):
        _, _, _, _, infos = env.step({})
        out.append(infos)
    return out


@dataclass
class Silent(Fault, TransmitHooks):
    """Sends nothing at all (rejected as missing in its first round)."""

    stage = Stage.TRANSMIT

    def tamper_outgoing(self, sender, receiver, packet, history):
        return None


def test_last_phase_king_through_env_step_keeps_the_fused_picture(small_bank):
    """Through env.step: the fused picture equals that of a run where the king sends nothing
    (its report is out either way), every honest participant stays trusted, and the king is
    named in the round it deviates."""
    king = "cav_1"
    reference = _env_rounds(small_bank, (Silent("S", (king,), 0.0, 0.0),), 6)
    attacked = _env_rounds(small_bank, (last_king((king,)),), 6)
    nonempty = 0
    for r, (ref, got) in enumerate(zip(reference, attacked, strict=True)):
        for name, info in got.items():
            assert info["agreement"] == "agreed", (r, name)
            if name != king:
                assert info["status"] == "trusted", (r, name, info["status"])
        assert got[king]["status"] == "rejected", (r, got[king]["status"])
        assert got[king]["reason"] == ("deviation" if r == 0 else "revoked"), r
        fused = got["cav_0"]["fused"]["position"]
        assert np.array_equal(fused, ref["cav_0"]["fused"]["position"]), r
        nonempty += len(fused) > 0
    assert nonempty >= 4


@pytest.mark.parametrize(
    "cc",
    [
        one_slow_link(0.055),
        ChannelConfig(loss=0.1, attempts=1),
        ChannelConfig(loss=0.2, attempts=1),
    ],
    ids=["link-beyond-the-bound", "loss-10-no-retransmission", "loss-20-no-retransmission"],
)
def test_beyond_the_bound_the_outcome_says_so_and_names_the_king(cc):
    """Outside the model (a link slower than the bound, frames lost outright) honest views may
    differ: the outcome says so, the king's deviation is still proven in its first round (the
    RSU knows what each participant accepted), and no honest participant is rejected."""
    sc = Scenario(k=2, channel_config=cc)
    assert not cc.within_bound(tuple(sc.names))
    king = sc.names[1]
    honest, outs = play(sc, [king], 8)
    assert outs[0].rejected == {king: "deviation"}, outs[0].evidence
    for r, out in enumerate(outs):
        assert set(out.rejected) <= {king}, (r, out.rejected)
        same = len({out.views[q] for q in honest}) == 1
        assert out.status == ("agreed" if same else "disagreed"), r
        if r:
            assert out.rejected == {king: "revoked"}, r


def test_default_channel_and_retransmission_are_within_the_bound():
    names = ("a", "b", "c")
    assert ChannelConfig().within_bound(names)
    assert ChannelConfig(loss=0.2).within_bound(names)  # the 8th copy arrives by 24 ms
    assert ChannelConfig().delay_bound_s == 0.05
    assert not ChannelConfig(ba_step_timeout_s=0.02, loss=0.2).within_bound(names)
    assert not ChannelConfig(links={("a", "b"): (0.0495, 0.0)}).within_bound(names)
