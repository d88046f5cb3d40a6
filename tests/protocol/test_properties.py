"""Hypothesis: agreement and validity of whole protocol rounds under random Byzantine schedules
and lossy links. One participant (t = 1 at n = 6) misbehaves at random, frame by
frame, with everything its own keys allow; the channel loses up to 10 % of the frames."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from conclave_env.protocol import ChannelConfig, TransmitHooks, decode
from conclave_env.protocol.wire import BaMessage, EchoMessage, VoteMessage
from conclave_env.stages import Fault, Stage
from tests.protocol.conftest import Scenario, make_reports

ACTIONS = ("pass", "drop", "forge", "nothing", "undecided", "decided", "unkeyed", "resign")


@dataclass
class Chaos(Fault, TransmitHooks):
    """Per frame, one action drawn from ``actions`` by a seeded Generator."""

    stage = Stage.TRANSMIT
    seed: int = 0
    actions: tuple[str, ...] = ACTIONS
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def tamper_outgoing(self, sender, receiver, packet, history):
        act = self.actions[int(self.rng.integers(len(self.actions)))]
        if act == "drop":
            return None
        msg = decode(packet)
        if packet[3] == 1:  # sensing
            if act == "resign":  # equivocation: a different report to this receiver
                rep = replace(msg.report, speed=msg.report.speed + 1.0)
                return history.reseal(replace(msg, report=rep))
            return packet
        if not isinstance(msg, EchoMessage | VoteMessage | BaMessage) or receiver == "rsu_0":
            if isinstance(msg, VoteMessage) and act == "undecided":
                entries = tuple((a, v, False) for a, v, _ in msg.entries)
                return history.relink(replace(msg, entries=entries))
            return packet
        if act == "unkeyed":
            return packet[:-16] + bytes(16)
        entries = list(msg.entries)
        if not entries:
            return packet
        j = int(self.rng.integers(len(entries)))
        e = list(entries[j])
        if act == "forge":
            e[1] = self.rng.bytes(32)
        elif act == "nothing":
            e[1] = None
        elif act == "undecided" and isinstance(msg, VoteMessage):
            e[2] = False
        elif act == "decided" and isinstance(msg, VoteMessage):
            e[2] = True
        else:
            return packet
        entries[j] = tuple(e)
        return history.relink(replace(msg, entries=tuple(entries)))


@settings(max_examples=12, deadline=None)
@given(
    st.sampled_from([0.0, 0.01, 0.05, 0.1]),
    st.integers(0, 5),
    st.integers(0, 2**31),
    st.lists(st.sampled_from(ACTIONS), min_size=1, max_size=4, unique=True),
)
def test_agreement_and_validity_under_random_byzantine_schedules(loss, byz, seed, actions):
    sc = Scenario(k=2, seed=seed % 1000, channel_config=ChannelConfig(loss=loss))
    bad = sc.names[byz]
    fault = Chaos("X", (bad,), 0.0, 0.0, seed=seed, actions=("pass", *actions))
    honest = [n for n in sc.names if n != bad]
    for r in range(3):
        reps = make_reports(sc.names, r, sc.data, 2)
        out = sc.proto.run_round(r, float(r), reps, (fault,))
        assert set(out.rejected) <= {bad}, (r, out.rejected, out.evidence)  # honest never
        # agreement: every honest participant ends with the very same view
        views = {out.views[q] for q in honest}
        assert len(views) == 1, (r, loss, actions)
        assert out.status == "agreed"
        # validity: each honest slot holds its owner's own report, as sent
        for s in honest:
            assert s in out.agreed, (r, s, loss, actions)
            assert out.agreed[s].equals(reps[s])
        # the Byzantine slot: its own report or nothing
        if bad in out.agreed:
            assert out.agreed[bad].sender == bad
