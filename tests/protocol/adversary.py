"""An adversary harness: insiders that hold their own keys and compose strategies frame by
frame, and channels within (or beyond) the protocol's timing model.

``STRATEGIES`` maps a strategy's name to a rewrite of one of the insider's own link frames
(echo, vote or BA: ``rewrite(msg, ctx) -> msg``; None keeps it, ``DROP`` sends nothing). A new
strategy is one more entry. ``Insider`` applies its strategies in order and re-MACs the result
with its own link key, as a participant running its own code could. ``Equivocator`` gives
honest participants different inputs (two signed reports a round, echoes and BA values to
match), and ``worst_case_links`` times its split to land before the honest evidence.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from conclave_env.protocol import ChannelConfig, TransmitHooks, decode
from conclave_env.protocol.wire import MAX_ENTRIES, BaMessage, EchoMessage, VoteMessage
from conclave_env.stages import Fault, Stage

DROP = object()
LIST_LIMIT = MAX_ENTRIES  # the wire's bound on a list's entries


@dataclass
class Context:
    """What a strategy may use: the insider, the receiver, the round's peers, a Generator."""

    sender: str
    receiver: str
    peers: tuple[str, ...]
    rng: np.random.Generator
    pads: dict = field(default_factory=dict)  # one padded entries object per frame kind


def _king_values(pick: Callable) -> Callable:
    def rewrite(msg, ctx):
        if not (isinstance(msg, BaMessage) and msg.step == 3):
            return None
        vals = dict(msg.entries)
        return replace(msg, entries=tuple((a, pick(a, vals, ctx)) for a, _ in msg.entries))

    return rewrite


def _undecided(msg, ctx):
    if isinstance(msg, VoteMessage):
        return replace(msg, entries=tuple((a, v, False) for a, v, _ in msg.entries))
    return None


def _omit_proposal(msg, ctx):
    if isinstance(msg, BaMessage) and msg.step == 2:
        return replace(msg, entries=())
    return None


def _wrong_step(msg, ctx):
    if isinstance(msg, BaMessage):
        return replace(msg, step=1 + msg.step % 3)
    return None


def _pad(msg, ctx):
    """Pad the frame's list to the wire's limit with junk entries (named slots that are no
    participant, holding nothing)."""
    if not isinstance(msg, EchoMessage | VoteMessage | BaMessage):
        return None
    key = (type(msg), msg.round, getattr(msg, "phase", 0), getattr(msg, "step", 0))
    entries = ctx.pads.get(key)
    if entries is None or entries[: len(msg.entries)] != msg.entries:
        extra = LIST_LIMIT - len(msg.entries)
        if isinstance(msg, VoteMessage):
            junk = tuple((f"j{i:04d}", None, False) for i in range(extra))
        else:
            junk = tuple((f"j{i:04d}", None) for i in range(extra))
        entries = ctx.pads[key] = msg.entries + junk
    return replace(msg, entries=entries)


def _pad_one(msg, ctx):
    """One junk entry more than the frame should hold (under any length bound)."""
    if isinstance(msg, VoteMessage):
        return replace(msg, entries=(*msg.entries, ("junk", None, False)))
    if isinstance(msg, EchoMessage | BaMessage):
        return replace(msg, entries=(*msg.entries, ("junk", None)))
    return None


def _selective_silence(msg, ctx):
    """Nothing to the last peer (a delay past every deadline, towards one receiver)."""
    return DROP if ctx.receiver == ctx.peers[-1] else None


#: every strategy the harness can compose; extend by adding an entry
STRATEGIES: dict[str, Callable] = {
    "undecided": _undecided,
    "omit-proposal": _omit_proposal,
    "king-none": _king_values(lambda a, vals, ctx: None),
    "king-own": _king_values(lambda a, vals, ctx: vals.get(ctx.sender, vals[a])),
    "king-other": _king_values(
        lambda a, vals, ctx: next((v for s, v in vals.items() if s != a), vals[a])
    ),
    "king-random": _king_values(lambda a, vals, ctx: ctx.rng.bytes(32)),
    "wrong-step": _wrong_step,
    "pad": _pad,
    "pad-one": _pad_one,
    "selective-silence": _selective_silence,
}

#: strategies whose every use the RSU proves in the round (the insider is rejected)
PROVABLE = {"omit-proposal", "king-none", "king-random", "wrong-step", "pad", "pad-one"}


@dataclass
class Insider(Fault, TransmitHooks):
    """Applies ``strategies`` (names in ``STRATEGIES``) to each of its own link frames."""

    stage = Stage.TRANSMIT
    strategies: tuple[str, ...] = ()
    seed: int = 0
    pads: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] not in (2, 3, 5) or not self.strategies:
            return packet
        msg = decode(packet)
        ctx = Context(sender, receiver, history.peers, self.rng, self.pads)
        changed = False
        for name in self.strategies:
            new = STRATEGIES[name](msg, ctx)
            if new is DROP:
                return None
            if new is not None:
                msg, changed = new, True
        return history.relink(msg) if changed else packet


def within_bound_channel(
    loss: float = 0.0,
    slow: tuple[str, str] | None = None,
    slow_delay: float = 0.0,
    insider_delays: dict[tuple[str, str], float] | None = None,
) -> ChannelConfig:
    """A channel within the timing model: retransmission on, one honest link up to the bound
    (``slow``), and any delay the insiders choose on their own links (``insider_delays``)."""
    base = ChannelConfig(loss=loss)
    links = {}
    if slow is not None:
        top = base.delay_bound_s - base.worst_arrival_s(0.0, loss)
        links[slow] = (max(0.0, min(slow_delay, top)), loss)
    for link, delay in (insider_delays or {}).items():
        links[link] = (delay, loss)
    return replace(base, links=links)


SENSING = 1  # a sensing frame's type code


@dataclass
class Equivocator(Fault, TransmitHooks):
    """Each insider signs two reports per round: ``A`` to every receiver outside ``group_b``,
    ``B`` (the same report, speed + 1 m/s) to those in it. Its echoes and BA frames then name,
    for every insider's slot, the digest that receiver's group got ("consistent"), the other
    group's ("cross"), or one drawn per frame among A, B and none ("random"); honest slots are
    echoed as received."""

    stage = Stage.TRANSMIT
    group_b: frozenset = frozenset()
    mode: str = "consistent"
    seed: int = 0
    digests: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def _value(self, slot: str, receiver: str, rnd: int):
        a, b = self.digests.get((rnd, slot), (None, None))
        if self.mode == "random":
            return (a, b, None)[int(self.rng.integers(3))]
        in_b = receiver in self.group_b
        return b if in_b == (self.mode == "consistent") else a

    def tamper_outgoing(self, sender, receiver, packet, history):
        msg = decode(packet)
        if packet[3] == SENSING:
            other = history.reseal(
                replace(msg, report=replace(msg.report, speed=msg.report.speed + 1.0))
            )
            self.digests[history.round, sender] = (
                hashlib.sha256(packet[:-64]).digest(),
                hashlib.sha256(other[:-64]).digest(),
            )
            return other if receiver in self.group_b else packet
        if isinstance(msg, EchoMessage | BaMessage):
            mine = set(self.target)
            entries = tuple(
                (s, self._value(s, receiver, history.round) if s in mine else v)
                for s, v in msg.entries
            )
            return history.relink(replace(msg, entries=entries))
        return packet


def worst_case_links(names, insiders, group_a, group_b) -> ChannelConfig:
    """Insiders' frames arrive at once; honest frames from group A to group B at 45 ms, within
    the bound: the insiders' split reaches everyone before the honest evidence against it."""
    links = {}
    for a in names:
        for b in [*names, "rsu_0"]:
            if a == b:
                continue
            if a in insiders:
                links[a, b] = (0.0, 0.0)
            elif a in group_a and b in group_b:
                links[a, b] = (0.045, 0.0)
    cc = ChannelConfig(links=links)
    assert cc.within_bound((*names, "rsu_0"))
    return cc
