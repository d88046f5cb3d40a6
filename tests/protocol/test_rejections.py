"""The RSU rejects what it can prove, in the round it happens: padded or malformed link
frames it sees on the air, BA frames with a wrong step, and omissions of values due."""

from __future__ import annotations

import pytest

from tests.protocol.adversary import Insider
from tests.protocol.conftest import Scenario


@pytest.mark.parametrize(
    "strategies,reason",
    [
        (("pad",), "malformed"),
        (("pad-one",), "malformed"),
        (("undecided", "pad"), "malformed"),
        (("undecided", "wrong-step"), "deviation"),
        (("undecided", "omit-proposal"), "deviation"),
        (("undecided", "king-none"), "deviation"),
    ],
    ids=["padded", "one-junk-entry", "padded-ba", "wrong-step", "omitted-proposal", "king-none"],
)
def test_a_provable_deviation_is_rejected_in_its_round(strategies, reason):
    sc = Scenario(k=2)
    bad = sc.names[1]  # the king of the last phase at t = 1
    f = Insider("I", (bad,), 0.0, 0.0, strategies=strategies)
    honest = [q for q in sc.names if q != bad]
    for r in range(3):
        out = sc.step(r, (f,))
        assert out.rejected == {bad: reason if r == 0 else "revoked"}, (r, out.evidence)
        assert out.status == "agreed"
        assert all(s in out.agreed for s in honest)


def test_padded_ba_frames_are_never_parsed():
    """A BA frame longer than any valid frame of the round is refused on its length."""
    sc = Scenario(k=2)
    f = Insider("I", ("cav_1",), 0.0, 0.0, strategies=("undecided", "pad"))
    out = sc.step(0, (f,))
    notes = " ".join(out.evidence["cav_1"])
    assert "BaMessage to" in notes and "over the round's" in notes
