"""One consensus round's state, and the outcome read from it.

A round is a ``RoundState`` passed through one phase function per phase, in order (engine.py's
``ConclaveProtocol.run_round`` drives them): ``sensing`` (sensing.py: signed broadcast),
``echo``, ``decide``, ``vote`` and ``ba_directive`` (voting.py: Bosco's one step over MAC'd
links and the RSU's signed BA directive), ``agreement`` (agreement.py: phase king for the
senders not decided in one step). Link authentication, the witness's checks of link frames
and the sending of frames through a participant's transmit faults are in linkauth.py. The RSU
witnesses every transmission and alone decides rejections, from what was put on the air and
what it can verify; ``outcome`` reads the round's result from the state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from conclave_env.protocol.bosco import BoscoConfig
from conclave_env.protocol.channel import Channel, ChannelConfig
from conclave_env.protocol.checks import Evidence
from conclave_env.protocol.hooks import PacketHistory
from conclave_env.protocol.rsu import RoadsideUnit
from conclave_env.protocol.wire import HEADER, TAG, CachedDecoder, Message, ProtocolError
from conclave_env.protocol.wirelog import WireLog
from conclave_env.report import SensingReport

if TYPE_CHECKING:
    from conclave_env.protocol.engine import ConclaveProtocol


@dataclass
class ProtocolOutcome:
    """One round's result: the agreed reports, who is rejected and why, and the wire log
    (a frozen ``WireLog``: reads as the list of (round, sender, receiver, bytes) entries)."""

    agreed: dict[str, SensingReport]
    rejected: dict[str, str]
    evidence: dict[str, list[str]]
    transcript: WireLog
    one_step: bool
    n: int
    t: int
    weakly_one_step: bool
    strongly_one_step: bool
    ba_senders: tuple[str, ...] = field(default_factory=tuple)
    #: "agreed" when every participant not rejected ends with the same view, else "disagreed"
    #: (then ``agreed`` holds only the slots all of them hold alike; ``disputed`` the others)
    status: str = "agreed"
    #: the episode's fault bound (the round's ``t`` is lower when fewer are present)
    roster_t: int = 0
    disputed: tuple[str, ...] = ()
    #: each participant's own final view: per slot (in sorted name order) a digest or None
    views: dict[str, tuple[bytes | None, ...]] = field(default_factory=dict)


class Sent:
    """Which links a phase put a frame on: whole senders (no faults) and single pairs."""

    __slots__ = ("complete", "pairs")

    def __init__(self) -> None:
        self.complete: set[str] = set()
        self.pairs: set[tuple[str, str]] = set()

    def __contains__(self, link: tuple[str, str]) -> bool:
        return link[0] in self.complete or link in self.pairs


@dataclass(slots=True, eq=False)
class RoundState:
    """Everything one round knows: its inputs, what each phase wrote, and the round's memos.

    Value ids: every digest seen in the round is interned once (``intern``); id 0 stands
    for "nothing received" (None). Slots are the participants in ``participants`` order."""

    # --- the round's inputs --------------------------------------------------------------
    protocol: ConclaveProtocol
    round: int
    time: float
    epoch: int
    participants: tuple[str, ...]  # sorted names of those present
    reports: dict[str, SensingReport]  # each participant's own report
    hooks: dict  # name -> its active transmit faults
    bosco: BoscoConfig
    transmissions: WireLog  # every frame put on the air this round
    # --- fixed for the round (set from the inputs) ---------------------------------------
    n: int = field(init=False)
    index_of: dict[str, int] = field(init=False)
    rsu: RoadsideUnit = field(init=False)
    rsu_round_pubs: dict[int, bytes] = field(init=False)  # epoch -> the RSU's round key
    channel_config: ChannelConfig = field(init=False)
    channel: Channel = field(init=False)
    decoder: CachedDecoder = field(init=False)
    # no valid echo, vote or BA frame of this round is longer: a receiver name, round,
    # sender, phase and step (at most 200 bytes), then at most one entry per participant
    # (a name of up to 64 bytes with its length, a value tag, a digest, a flag)
    link_bound: int = field(init=False)
    # --- written by every phase ----------------------------------------------------------
    evidence: Evidence = field(default_factory=Evidence)
    value_of: list[bytes | None] = field(default_factory=lambda: [None])  # value id -> digest
    id_of: dict[bytes, int] = field(default_factory=dict)  # digest -> value id
    report_of: dict[bytes, SensingReport] = field(default_factory=dict)  # digest -> report
    # --- sensing -------------------------------------------------------------------------
    # per receiver, the value id it accepted per slot owner; when it sends its echo
    accepted: dict[str, dict[str, int]] = field(init=False)
    echo_time: dict[str, float] = field(default_factory=dict)
    # digest -> the slot owner that validly signed it this round (as the RSU verified it
    # on the air): the only values agreement may decide for that slot, besides "nothing"
    signed_by: dict[bytes, str] = field(default_factory=dict)
    # --- echo ----------------------------------------------------------------------------
    own_values: dict[str, np.ndarray] = field(default_factory=dict)  # accepted, as value ids
    # per receiver (the RSU included), what it accepted in time: (arrival, sender, entries)
    echoes: dict[str, list[tuple[float, int, tuple]]] = field(default_factory=dict)
    # value ids each sender put on the air to each receiver, per slot (sender, receiver, slot)
    echo_on_air: np.ndarray = field(init=False)
    # --- decide (Bosco's step): each participant's value and decided flag per slot -------
    bosco_value: dict[str, np.ndarray] = field(default_factory=dict)
    bosco_decided: dict[str, np.ndarray] = field(default_factory=dict)
    vote_time: dict[str, float] = field(default_factory=dict)  # when each one votes
    # --- vote: the votes the RSU accepted, by sender index: (value ids, decided flags) ---
    rsu_votes: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    # --- BA directive: the senders in it, and the slots each participant runs BA for ----
    ba_senders: tuple[str, ...] = ()
    ba_slots: dict[str, tuple[str, ...]] = field(init=False)
    # --- agreement: each participant's final view (value id per slot) --------------------
    views: dict[str, np.ndarray] = field(default_factory=dict)
    # --- memos of pure functions over the round's frames (same results, computed once) ---
    entry_ids_memo: dict[int, tuple[tuple, np.ndarray | None]] = field(default_factory=dict)
    histories: dict[str, PacketHistory] = field(default_factory=dict)
    link_macs: dict[tuple[str, str], object] = field(default_factory=dict)
    link_rows: list | None = None  # linkauth.link_table
    sensing_parses: dict[int, tuple] = field(default_factory=dict)  # id(frame) -> parse
    sealed_frames: dict[int, tuple[bytes, bytes]] = field(default_factory=dict)  # by owners
    report_problems: dict[bytes, str | None] = field(default_factory=dict)  # digest -> verdict
    first_contents: dict[tuple, tuple] = field(default_factory=dict)  # (kind, ..., sender)
    content_verdicts: dict[int, tuple[tuple, bool]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        proto, names = self.protocol, self.participants
        self.n = len(names)
        self.index_of = {nm: i for i, nm in enumerate(names)}
        self.rsu = proto.rsu
        self.rsu_round_pubs = {e: k.round_pub for e, k in self.rsu.epoch_keys.items()}
        self.channel_config = proto.channel_config
        nodes = (*names, self.rsu.name)
        kept = proto.channel_cache  # a Channel is a pure function of its config and nodes
        if kept is None or kept.config is not self.channel_config or kept.nodes != nodes:
            kept = proto.channel_cache = Channel(self.channel_config, nodes)
        self.channel = kept
        self.decoder = proto.decoder
        self.link_bound = HEADER.size + 200 + 99 * self.n + TAG
        self.accepted = {q: {} for q in names}
        self.echo_on_air = np.full((self.n, self.n, self.n), -1, np.int64)
        self.ba_slots = {q: () for q in names}

    # --- helpers every phase uses --------------------------------------------------------
    def intern(self, v: bytes | None) -> int:
        """The value id of digest ``v`` (0 for None), assigned on first sight."""
        if v is None:
            return 0
        i = self.id_of.get(v)
        if i is None:
            i = self.id_of[v] = len(self.value_of)
            self.value_of.append(v)
        return i

    def note(self, accused: str, reason: str, observer: str, detail: str) -> None:
        """Evidence against ``accused``: the RSU's own observation, or a participant's."""
        if observer == self.rsu.name:
            self.evidence.witness(accused, reason, detail, observer)
        else:
            self.evidence.add(accused, reason, observer, detail)

    def decode(self, pkt: bytes) -> Message | None:
        """The message a frame carries, or None if it is malformed."""
        try:
            return self.decoder(pkt)
        except ProtocolError:
            return None

    def oversized(self, pkt: bytes, kind: type, sender: str, receiver: str) -> bool:
        """A link frame longer than any valid frame of the round: malformed, seen on the air
        by the RSU (and by the receiver), and never parsed."""
        if len(pkt) <= self.link_bound:
            return False
        size, bound = len(pkt), self.link_bound
        detail = f"{kind.__name__} to {receiver} of {size} bytes, over the round's {bound}"
        self.note(sender, "malformed", self.rsu.name, detail)
        return True

    def entry_ids(self, entries: tuple, names: tuple[str, ...]) -> np.ndarray | None:
        """Value ids of (name, value, ...) entries, None unless they list exactly ``names``."""
        hit = self.entry_ids_memo.get(id(entries))
        if hit is not None and hit[0] is entries:
            return hit[1]
        ids = None
        if len(entries) == len(names) and tuple([e[0] for e in entries]) == tuple(names):
            known, intern = self.id_of.get, self.intern
            out = []
            for e in entries:
                v = e[1]
                i = 0 if v is None else known(v)
                out.append(intern(v) if i is None else i)
            ids = np.array(out, np.int64)
        self.entry_ids_memo[id(entries)] = (entries, ids)
        return ids

    def entries_of(self, ids: np.ndarray, flags: list | None = None) -> tuple:
        """The (name, value[, flag]) entries of value ids ``ids`` over the participants; their
        ``entry_ids`` is ``ids`` (each value is interned once), recorded as such."""
        names, values = self.participants, self.value_of
        vals = [values[v] for v in ids.tolist()]
        if flags is None:
            entries = tuple(zip(names, vals, strict=True))
        else:
            entries = tuple(zip(names, vals, flags, strict=True))
        self.entry_ids_memo[id(entries)] = (entries, np.array(ids, np.int64))
        return entries

    def witness_missing(self, sent: Sent, senders, receivers, what: str) -> None:
        """The RSU notes every link of ``senders`` to ``receivers`` with nothing sent."""
        for a in senders:
            if a in sent.complete:
                continue
            for q in receivers:
                if q != a and (a, q) not in sent:
                    self.note(a, "missing", self.rsu.name, f"no {what} frame to {q}")


def outcome(state: RoundState) -> ProtocolOutcome:
    """The round's result as its participants' final views make it: the slots every judged
    (not rejected) participant holds alike, with the slot owner's own signed report."""
    cfg, names = state.bosco, state.participants
    rejected = state.evidence.verdict()
    values, signed_by = state.value_of, state.signed_by
    views = {q: tuple([values[v] for v in state.views[q].tolist()]) for q in names}
    judged = [views[q] for q in names if q not in rejected]
    status = "agreed" if len(set(judged)) <= 1 else "disagreed"
    agreed: dict[str, SensingReport] = {}
    disputed: list[str] = []
    for j, a in enumerate(names):
        column = {row[j] for row in judged}
        if len(column) != 1:
            disputed.append(a)
            continue
        d = column.pop()
        # only the slot owner's own signed report can sit in its slot
        if d is not None and signed_by.get(d) == a and a not in rejected:
            agreed[a] = state.report_of[d]
    return ProtocolOutcome(
        agreed=agreed,
        rejected=rejected,
        evidence=state.evidence.notes,
        transcript=state.transmissions,
        one_step=not state.ba_senders,
        n=state.n,
        t=cfg.t,
        weakly_one_step=cfg.weakly_one_step,
        strongly_one_step=cfg.strongly_one_step,
        ba_senders=state.ba_senders,
        status=status,
        roster_t=state.protocol.roster_t,
        disputed=tuple(disputed),
        views=views,
    )
