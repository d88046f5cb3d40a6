"""The phases of one consensus round over the simulated channel.

sensing (signed broadcast) -> echo of the accumulated set (Bosco vote, MAC'd per link) ->
Bosco decide/adopt -> vote (result, to peers and RSU) -> RSU's signed BA directive ->
phase-king agreement for the senders not decided in one step. The RSU witnesses every
transmission and alone decides rejections, from what was put on the air and what it can verify.

The phases live in their own modules (sensing.py, voting.py, agreement.py; the per-link
authentication in linkauth.py); this one holds the round's shared state and helpers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from conclave_env.protocol.agreement import AgreementPhase
from conclave_env.protocol.bosco import BoscoConfig
from conclave_env.protocol.channel import Channel
from conclave_env.protocol.checks import Evidence
from conclave_env.protocol.crypto import sign
from conclave_env.protocol.hooks import PacketHistory
from conclave_env.protocol.linkauth import LinkAuth, Sent
from conclave_env.protocol.sensing import SensingPhase
from conclave_env.protocol.voting import VotingPhases
from conclave_env.protocol.wire import (
    HEADER,
    TAG,
    Message,
    ProtocolError,
    link_common,
    link_head,
    name_bytes,
    seal,
)
from conclave_env.report import SensingReport

if TYPE_CHECKING:
    from conclave_env.protocol.engine import ConclaveProtocol, ProtocolOutcome
    from conclave_env.protocol.wirelog import WireLog


# what encoding a message an insider's hook made may raise: no frame can carry it
_UNENCODABLE = (ProtocolError, TypeError, ValueError, AttributeError, OverflowError, KeyError)
_IMMUTABLE = frozenset((str, bytes, bool, int, type(None)))


def _relink_key(msg: Message) -> tuple | None:
    """What a link frame's common part is a function of (its type, round, sender, phase,
    step and entries), or None if that is not a hashable plain value."""
    fields = (msg.round, msg.sender, getattr(msg, "phase", None), getattr(msg, "step", None))
    entries = getattr(msg, "entries", None)
    if type(entries) is not tuple or not {type(x) for x in fields} <= _IMMUTABLE:
        return None
    key = (type(msg), *fields, entries)
    try:
        hash(key)
    except TypeError:
        return None
    return key


def _immutable(entries: tuple) -> bool:
    """Entries of tuples of immutable values only (their encoding cannot change later)."""
    if not all(type(e) is tuple for e in entries):
        return False
    return {type(x) for e in entries for x in e} <= _IMMUTABLE


class RoundRunner(SensingPhase, VotingPhases, AgreementPhase, LinkAuth):
    """State of one round; ``run()`` executes every phase and returns the outcome."""

    def __init__(
        self,
        proto: ConclaveProtocol,
        round: int,
        time: float,
        epoch: int,
        names: tuple[str, ...],
        reports: dict[str, SensingReport],
        hooks: dict,
        cfg: BoscoConfig,
        tx: WireLog,
    ) -> None:
        self.p = proto
        self.round, self.time, self.epoch = round, time, epoch
        self.names, self.reports, self.hooks, self.cfg, self.tx = names, reports, hooks, cfg, tx
        self.n = len(names)
        # no valid echo, vote or BA frame of this round is longer: a receiver name, round,
        # sender, phase and step (at most 200 bytes), then at most one entry per participant
        # (a name of up to 64 bytes with its length, a value tag, a digest, a flag)
        self.link_bound = HEADER.size + 200 + 99 * self.n + TAG
        self.idx = {nm: i for i, nm in enumerate(names)}
        self.rsu = proto.rsu
        self.cc = proto.channel_config
        nodes = (*names, self.rsu.name)
        kept = proto.channel_cache  # a Channel is a pure function of its config and nodes
        if kept is None or kept.config is not self.cc or kept.nodes != nodes:
            kept = proto.channel_cache = Channel(self.cc, nodes)
        self.channel = kept
        self.ev = Evidence()
        self.values: list[bytes | None] = [None]
        self.ids: dict[bytes, int] = {}
        self.by_digest: dict[bytes, SensingReport] = {}
        self._entry_cache: dict[int, tuple[tuple, np.ndarray | None]] = {}
        self._hist: dict[str, PacketHistory] = {}
        self._macs: dict[tuple[str, str], object] = {}
        self._link_table: list | None = None
        self._sensing_memo: dict[int, tuple] = {}
        self._sealed: dict[int, tuple[bytes, bytes]] = {}
        self._contents: dict[bytes, str | None] = {}  # digest -> validation verdict
        self.rsu_pubs = {e: k.round_pub for e, k in self.rsu.epoch_keys.items()}
        # --- the round's protocol state, phase by phase (each phase fills its part) ---------
        # sensing: per receiver, the value id it accepted per slot owner; when it echoes
        self.accepted: dict[str, dict[str, int]] = {q: {} for q in names}
        self.echo_send: dict[str, float] = {}
        # digest -> the slot owner that validly signed it this round (as the RSU verified it
        # on the air): the only values agreement may decide for that slot, besides "nothing"
        self.owner: dict[bytes, str] = {}
        # echo: value ids each sender put on the air to each receiver (sender, receiver, slot)
        self.echo_on_air = np.full((self.n, self.n, self.n), -1, np.int64)
        self._said: dict[tuple, tuple] = {}  # (kind, phase, step, sender) -> first contents
        self._content: dict[int, tuple[tuple, bool]] = {}  # id(entries) -> verdict
        # Bosco step: each participant's value and decided flag per slot
        self.value: dict[str, np.ndarray] = {}
        self.decided: dict[str, np.ndarray] = {}
        # directive and agreement: the slots each participant runs phase king for
        self.ba_set: dict[str, tuple[str, ...]] = {q: () for q in names}
        self.ba_senders: tuple[str, ...] = ()
        # final: each participant's own view (value id per slot)
        self.view: dict[str, np.ndarray] = {}

    # --- helpers ---------------------------------------------------------------------------
    def intern(self, v: bytes | None) -> int:
        if v is None:
            return 0
        i = self.ids.get(v)
        if i is None:
            i = self.ids[v] = len(self.values)
            self.values.append(v)
        return i

    def history(self, sender: str) -> PacketHistory:
        h = self._hist.get(sender)
        if h is None:
            key = self.p.members[sender].sign_key

            def reseal(msg: Message) -> bytes | None:
                try:
                    return seal(msg, lambda d: sign(key, b"sensing", d))[0]
                except _UNENCODABLE:
                    return None  # no frame can carry it: nothing is sent

            tag_for = self.tag_for(sender)
            commons: dict[tuple, tuple] = {}

            def relink(msg: Message) -> bytes | None:
                # one encoding of an insider's common part for all its receivers (a padded
                # frame sent to every peer is encoded once, not once per peer); None when
                # no frame can carry the message (nothing is sent)
                try:
                    key = _relink_key(msg)
                    hit = commons.get(key) if key is not None else None
                    if hit is None:
                        hit = link_common(msg)
                        if key is not None and _immutable(msg.entries):
                            commons[key] = hit
                    code, common = hit
                    head = link_head(code, name_bytes(msg.receiver), common)
                    return head + tag_for(msg.receiver, head)
                except _UNENCODABLE:
                    return None

            h = self._hist[sender] = PacketHistory(
                self.round, self.time, self.p.last_transcript, self.names, reseal, relink
            )
        return h

    def oversized(self, pkt: bytes, kind: type, p: str, q: str) -> bool:
        """A link frame longer than any valid frame of the round: malformed, seen on the air
        by the RSU (and by q), and never parsed."""
        if len(pkt) <= self.link_bound:
            return False
        detail = f"{kind.__name__} to {q} of {len(pkt)} bytes, over the round's {self.link_bound}"
        self.note(p, "malformed", self.rsu.name, detail)
        return True

    def emit(self, p: str, q: str, pkt: bytes) -> bytes | None:
        """Put a packet on the p->q link, through p's active transmit faults. The wire
        carries bytes: a hook's bytearray or memoryview goes on the air as the bytes it holds
        now (later changes to the insider's buffer never reach anyone), and anything that is
        not bytes at all (a message object, a number, text) is no frame: nothing is sent."""
        for f in self.hooks.get(p, ()):
            out = f.tamper_outgoing(p, q, pkt, self.history(p))
            if type(out) is not bytes:
                if not isinstance(out, bytes | bytearray | memoryview):
                    return None
                out = bytes(out)
            pkt = out
        self.tx.append((self.round, p, q, pkt))
        return pkt

    def decode(self, pkt: bytes) -> Message | None:
        try:
            return self.p.decoder(pkt)
        except ProtocolError:
            return None

    def note(self, accused: str, reason: str, observer: str, detail: str) -> None:
        if observer == self.rsu.name:
            self.ev.witness(accused, reason, detail, observer)
        else:
            self.ev.add(accused, reason, observer, detail)

    def entry_ids(self, entries: tuple, names: tuple[str, ...]) -> np.ndarray | None:
        """Value ids of (name, value, ...) entries, None unless they list exactly ``names``."""
        hit = self._entry_cache.get(id(entries))
        if hit is not None and hit[0] is entries:
            return hit[1]
        ids = None
        if len(entries) == len(names) and tuple([e[0] for e in entries]) == tuple(names):
            known, intern = self.ids.get, self.intern
            out = []
            for e in entries:
                v = e[1]
                i = 0 if v is None else known(v)
                out.append(intern(v) if i is None else i)
            ids = np.array(out, np.int64)
        self._entry_cache[id(entries)] = (entries, ids)
        return ids

    def entries_of(
        self, ids: np.ndarray, names: tuple[str, ...], values: list, flags: list | None = None
    ) -> tuple:
        """The (name, value[, flag]) entries of value ids ``ids`` over ``names``; their
        ``entry_ids`` is ``ids`` (each value is interned once), recorded as such."""
        vals = [values[v] for v in ids.tolist()]
        if flags is None:
            entries = tuple(zip(names, vals, strict=True))
        else:
            entries = tuple(zip(names, vals, flags, strict=True))
        if tuple(names) == self.names:
            self._entry_cache[id(entries)] = (entries, np.array(ids, np.int64))
        return entries

    def witness_missing(self, sent: Sent, senders, receivers, what: str) -> None:
        """The RSU notes every link of ``senders`` to ``receivers`` with nothing sent."""
        for p in senders:
            if p in sent.complete:
                continue
            for q in receivers:
                if q != p and (p, q) not in sent:
                    self.note(p, "missing", self.rsu.name, f"no {what} frame to {q}")

    # --- the round -------------------------------------------------------------------------
    def run(self) -> ProtocolOutcome:
        from conclave_env.protocol.engine import ProtocolOutcome

        cfg = self.cfg
        self.ba_senders = ()
        if self.n:
            self.sensing()
            self.echo_and_vote()
            self.agreement()
        rejected = self.ev.verdict()
        values, owner = self.values, self.owner
        views = {q: tuple([values[v] for v in self.view[q].tolist()]) for q in self.names}
        judged = [views[q] for q in self.names if q not in rejected]
        status = "agreed" if len(set(judged)) <= 1 else "disagreed"
        agreed: dict[str, SensingReport] = {}
        disputed: list[str] = []
        for j, a in enumerate(self.names):
            column = {row[j] for row in judged}
            if len(column) != 1:
                disputed.append(a)
                continue
            d = column.pop()
            # only the slot owner's own signed report can sit in its slot
            if d is not None and owner.get(d) == a and a not in rejected:
                agreed[a] = self.by_digest[d]
        return ProtocolOutcome(
            agreed=agreed,
            rejected=rejected,
            evidence=self.ev.notes,
            transcript=self.tx,
            one_step=not self.ba_senders,
            n=self.n,
            t=cfg.t,
            weakly_one_step=cfg.weakly_one_step,
            strongly_one_step=cfg.strongly_one_step,
            ba_senders=self.ba_senders,
            status=status,
            roster_t=self.p.roster_t,
            disputed=tuple(disputed),
            views=views,
        )
