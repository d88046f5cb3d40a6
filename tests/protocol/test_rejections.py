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


def test_no_frame_lists_more_entries_than_a_roster_holds(monkeypatch):
    """The wire's list bound is the roster bound: a frame listing more entries than it can be
    neither encoded (an insider's padded frame is not sent) nor decoded, and a roster larger
    than it is refused at reset."""
    import numpy as np

    from conclave_env.errors import ConfigError
    from conclave_env.participants import ParticipantInfo
    from conclave_env.protocol import ConclaveProtocol
    from conclave_env.protocol.wire import (
        MAX_ENTRIES,
        EchoMessage,
        ProtocolError,
        _fields,
        _primitives,
        decode,
        encode,
    )

    entries = tuple((f"p{i:03d}", None) for i in range(MAX_ENTRIES + 1))
    with pytest.raises(ProtocolError, match=f"over limit {MAX_ENTRIES}"):
        encode(EchoMessage(0, "cav_1", "cav_2", entries, b"\0" * 16))
    assert decode(encode(EchoMessage(0, "cav_1", "cav_2", entries[:-1], b"\0" * 16)))
    # a frame one entry over the bound, made by an encoder without it, is refused on decode
    for module in (_fields, _primitives):
        monkeypatch.setattr(module, "MAX_ENTRIES", MAX_ENTRIES + 1)
    over = encode(EchoMessage(0, "cav_1", "cav_2", entries, b"\0" * 16))
    monkeypatch.undo()
    with pytest.raises(ProtocolError, match=f"over limit {MAX_ENTRIES}"):
        decode(over)
    sc = Scenario(k=2)
    info = sc.participants[0]
    roster = tuple(
        ParticipantInfo(f"cav_{i}", info.kind, info.sensors) for i in range(MAX_ENTRIES + 1)
    )
    with pytest.raises(ConfigError, match=f"at most {MAX_ENTRIES}"):
        ConclaveProtocol().reset(roster, np.random.default_rng(0))
