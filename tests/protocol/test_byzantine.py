"""Attacks by a Byzantine participant that holds its own keys.

Each attacker acts only through ``tamper_outgoing``: it rewrites its own echo, vote and BA
frames and re-MACs them with its own link keys (``history.relink``), as a real participant
could. Every test names the property that breaks if the defence is removed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import pytest

from conclave_env.protocol import ChannelConfig, TransmitHooks, decode
from conclave_env.protocol.wire import BaMessage, EchoMessage, VoteMessage
from conclave_env.stages import Fault, Stage
from tests.protocol.conftest import Scenario

HONEST_CIS = "cis_0"
KING = "cav_0"  # king of phase 0 at n = 6 (the order is public)


@dataclass
class LinkForger(Fault, TransmitHooks):
    """Rewrites its own link frames with ``rewrite(msg, history)`` (None: unchanged)."""

    stage = Stage.TRANSMIT
    rewrite: Callable = field(default=lambda msg, history: None)

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] not in (2, 3, 5):
            return packet
        new = self.rewrite(decode(packet), history)
        return packet if new is None else history.relink(new)


def undecided(msg, history):
    """Vote 'undecided' everywhere: forces the phase-king path every round."""
    if isinstance(msg, VoteMessage):
        return replace(msg, entries=tuple((a, v, False) for a, v, _ in msg.entries))
    return None


def king_forges(kind: str):
    """Vote undecided; as king, put a forged value into the honest CIS's slot."""

    def rewrite(msg, history):
        if isinstance(msg, VoteMessage):
            return undecided(msg, history)
        if isinstance(msg, BaMessage) and msg.step == 3:
            vals = dict(msg.entries)
            if kind == "other":
                forged = vals.get("cav_1")
            elif kind == "own":
                forged = vals.get(KING)
            else:
                forged = b"\x5a" * 32
            if forged is None:
                return None
            return replace(
                msg, entries=tuple((a, forged if a == HONEST_CIS else v) for a, v in msg.entries)
            )
        return None

    return rewrite


def slow_links() -> ChannelConfig:
    """A few honest links too slow for a BA step (20 ms) but fine for the others."""
    links = {(a, b): (0.03, 0.0) for a in ("cav_1", "cav_2") for b in ("cav_3", "cis_1")}
    return ChannelConfig(links=links)


def owners_ok(out) -> None:
    for slot, rep in out.agreed.items():
        assert rep.sender == slot, (slot, rep.sender)


@pytest.mark.parametrize("kind", ["other", "own", "fabricated"])
@pytest.mark.parametrize("loss", [0.0, 0.05, 0.1])
def test_byzantine_king_cannot_place_a_value_the_owner_did_not_sign(kind, loss):
    cc = slow_links() if loss == 0.0 else replace(slow_links(), loss=loss)
    sc = Scenario(k=2, channel_config=cc)
    f = LinkForger("X", (KING,), 0.0, 0.0, rewrite=king_forges(kind))
    for r in range(6):
        out = sc.step(r, (f,))  # a fabricated digest used to raise KeyError here
        owners_ok(out)
        if out.ba_senders and r == 0:
            assert out.rejected.get(KING) == "forged-value", (r, out.rejected, out.evidence)
        elif r > 0:
            assert out.rejected.get(KING) in ("forged-value", "revoked"), (r, out.rejected)
        assert set(out.rejected) <= {KING}


@pytest.mark.parametrize("loss", [0.01, 0.05, 0.1])
def test_validity_survives_forced_phase_king_under_loss(loss):
    """Every honest participant held the same real report: agreement must keep it."""
    sc = Scenario(k=2, seed=3, channel_config=ChannelConfig(loss=loss))
    f = LinkForger("X", (KING,), 0.0, 0.0, rewrite=undecided)
    for r in range(40):
        out = sc.step(r, (f,))
        assert out.status == "agreed", (r, out.status)
        assert not out.one_step
        honest = [n for n in sc.names if n != KING]
        views = {q: out.views[q] for q in honest}
        assert len(set(views.values())) == 1, (r, views)
        for s in honest:
            assert s in out.agreed and out.agreed[s].sender == s, (r, s)


def per_receiver_echo(msg, history):
    if isinstance(msg, EchoMessage) and msg.receiver == history.peers[-1]:
        return replace(msg, entries=tuple((a, None) for a, _ in msg.entries))
    return None


def fake_echo_digest(msg, history):
    if isinstance(msg, EchoMessage):
        return replace(
            msg, entries=tuple((a, b"\x11" * 32 if a == HONEST_CIS else v) for a, v in msg.entries)
        )
    return None


def false_decision(msg, history):
    """Claim a decision on a value nobody echoed (the slot's real digest, put in another)."""
    if isinstance(msg, VoteMessage):
        vals = {a: v for a, v, _ in msg.entries}
        return (
            replace(
                msg,
                entries=tuple((a, None if a == HONEST_CIS else v, True) for a, v, _ in msg.entries),
            )
            if vals.get(HONEST_CIS) is not None
            else None
        )
    return None


def no_key_tags(msg, history):
    return replace(msg, tag=bytes(16)) if isinstance(msg, EchoMessage | VoteMessage) else None


@dataclass
class Unkeyed(Fault, TransmitHooks):
    """Sends the all-zero 'no key yet' tag on every link frame, although it holds the keys."""

    stage = Stage.TRANSMIT

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] in (2, 3):
            return packet[:-16] + bytes(16)
        return packet


@pytest.mark.parametrize(
    "fault,reason",
    [
        (LinkForger("X", ("cav_2",), 0.0, 0.0, rewrite=per_receiver_echo), "equivocation"),
        (LinkForger("X", ("cav_2",), 0.0, 0.0, rewrite=fake_echo_digest), "forged-value"),
        (LinkForger("X", ("cav_2",), 0.0, 0.0, rewrite=false_decision), "false-decision"),
        (Unkeyed("X", ("cav_2",), 0.0, 0.0), "unkeyed-frame"),
    ],
    ids=["per-receiver-echo", "fake-digest", "false-decision", "no-key-tag"],
)
def test_link_frame_misbehaviour_is_attributed_within_two_rounds(fault, reason):
    sc = Scenario(k=2)
    seen = {}
    for r in range(2):
        out = sc.step(r, (fault,))
        owners_ok(out)
        assert set(out.rejected) <= {"cav_2"}, (r, out.rejected)
        for name, why in out.rejected.items():
            seen.setdefault(name, why)  # the first reason (then it is revoked)
    assert seen == {"cav_2": reason}


def test_lossy_rounds_that_cannot_agree_say_so():
    """No retransmission at 35 % loss: views differ in some rounds; the outcome says so and
    only the slots every participant holds alike are agreed."""
    sc = Scenario(k=2, channel_config=ChannelConfig(loss=0.35, attempts=1))
    statuses = []
    for r in range(30):
        out = sc.step(r)
        judged = [q for q in sc.names if q not in out.rejected]
        same = len({out.views[q] for q in judged}) == 1
        assert out.status == ("agreed" if same else "disagreed")
        for j, a in enumerate(sc.names):
            column = {out.views[q][j] for q in judged}
            assert (a in out.disputed) == (len(column) > 1)
            if a in out.disputed:
                assert a not in out.agreed
        statuses.append(out.status)
    assert "disagreed" in statuses and "agreed" in statuses


def test_env_infos_show_a_failed_agreement(small_bank):
    import conclave_env
    from conclave_env.defense import Defense
    from conclave_env.protocol import ConclaveProtocol

    proto = ConclaveProtocol(channel_config=ChannelConfig(loss=0.35, attempts=1))
    defense = Defense(auth="conclave", consensus="bosco", trust="conclave", protocol=proto)
    env = conclave_env.parallel_env(
        info_level="full", bank=small_bank, max_rounds=12, defense=defense
    )
    _, infos = env.reset(seed=1)
    assert all(i["agreement"] == "agreed" for i in infos.values())
    seen = set()
    for _ in range(12):
        _, _, _, _, infos = env.step({})
        seen |= {i["agreement"] for i in infos.values()}
    assert seen == {"agreed", "disagreed"}


@dataclass
class Misaddressed(Fault, TransmitHooks):
    """Sends every receiver the very frame object it built for its first receiver (validly
    tagged, but for someone else): a packet object the shortcuts have seen, on other links."""

    stage = Stage.TRANSMIT
    first: dict = field(default_factory=dict)

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] not in (2, 3, 5):
            return packet
        key = (history.round, packet[3], len(packet) - len(receiver))
        return self.first.setdefault(key, packet)


@pytest.mark.parametrize("undecided_too", [False, True])
def test_a_frame_built_for_one_receiver_is_taken_by_no_other(undecided_too):
    """Insider attack on the per-packet-object shortcuts (verdict reuse, same-key tag): the
    frame tagged for the first receiver, sent to the others. They refuse it (it names another
    receiver); no forged value is placed, honest views agree, nobody honest is rejected."""
    faults = (Misaddressed("X", ("cav_2",), 0.0, 0.0),)
    if undecided_too:  # phase king every round: BA frames misaddressed too
        faults += (LinkForger("U", ("cav_0",), 0.0, 0.0, rewrite=undecided),)
    sc = Scenario(k=2)
    for r in range(3):
        out = sc.step(r, faults)
        owners_ok(out)
        assert set(out.rejected) <= {"cav_2", "cav_0"}, (r, out.rejected)
        assert out.status == "agreed", (r, out.status)
        assert out.rejected.get("cav_2") in ("replay", "revoked"), (r, out.rejected)
