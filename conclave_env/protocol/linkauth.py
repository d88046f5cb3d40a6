"""Point-to-point authentication of link frames (echo, vote, BA), and one MAC'd send phase.

Each link's MAC comes from static X25519 between keys bound to identities by RSU-signed tokens;
it is derived once per pair of keys (protocol-wide) and looked up once per link per round.
"""

from __future__ import annotations

from hmac import compare_digest
from itertools import repeat
from typing import TYPE_CHECKING

import numpy as np

from conclave_env.protocol.crypto import NO_KEY_TAG, LinkMac
from conclave_env.protocol.wire import (
    HEADER,
    MAGIC,
    MAX_MESSAGE,
    VERSION,
    BaMessage,
    EchoMessage,
    Message,
    VoteMessage,
    link_common,
    link_heads,
    name_bytes,
)

if TYPE_CHECKING:
    from conclave_env.protocol.round import RoundRunner

_TAG = len(NO_KEY_TAG)
_NO_KEY = NO_KEY_TAG
_PACK = HEADER.pack
_HEAD = HEADER.size


class LinkAuth:
    """Mixin of RoundRunner: link MACs, the witness + receiver check of a frame, send phases."""

    def link_mac(self: RoundRunner, own: str, peer: str) -> LinkMac | None:
        """The own->peer MAC, if ``own`` has authenticated ``peer``'s X25519 key."""
        ck = (own, peer)
        hit = self._macs.get(ck, False)
        if hit is False:
            hit = self._macs[ck] = self._link_mac(own, peer)
        return hit

    def _link_mac(self: RoundRunner, own: str, peer: str) -> LinkMac | None:
        keys = self.p.link_keys
        if own == self.rsu.name:
            pub = self.rsu.kx_pubs.get(peer)
            if pub is None:
                return None
            return keys.mac_for(self.rsu.kx_key, self.rsu.kx_pub, own, pub, peer)
        m = self.p.members[own]
        if peer == self.rsu.name:
            pub = m.rsu_kx_pub
        else:
            tok = self.p.peer_tokens[own].get(peer)
            pub = tok.kx_pub if tok is not None else None
        if pub is None:
            return None
        return keys.mac_for(m.kx_key, m.credential.public.kx_pub, own, pub, peer)

    def tag_for(self: RoundRunner, sender: str):
        def tag(receiver: str, frame: bytes) -> bytes:
            k = self.link_mac(sender, receiver)
            return NO_KEY_TAG if k is None else k.tag(frame)

        return tag

    def link_frames(self: RoundRunner, template: Message, receivers: list[str]) -> list[bytes]:
        """``encode_link(template, receivers, self.tag_for(sender))``."""
        sender = template.sender
        out = []
        for q, head in zip(receivers, link_heads(template, receivers), strict=True):
            k = self.link_mac(sender, q)
            out.append(head + (NO_KEY_TAG if k is None else k.tag(head)))
        return out

    def link_frame(
        self: RoundRunner, pkt: bytes, kind: type, p: str, q: str, delivered: bool
    ) -> Message | None:
        """Check a MAC'd frame on the p->q link: as the RSU witness sees it (format and
        freshness; it cannot check a tag meant for someone else) and, if ``delivered``, as the
        receiver sees it (tag included). Returns the message if the receiver accepts it.
        Both share one parse and one set of format checks."""
        if self.oversized(pkt, kind, p, q):
            return None
        msg = self.p.decoder.lookup(pkt)
        if type(msg) is not kind or msg.sender != p or msg.round != self.round or msg.receiver != q:
            self._blame_frame(msg, kind, p, q, delivered)
            return None
        if not delivered or msg.tag == NO_KEY_TAG:
            return None  # a NO_KEY tag: the sender had not authenticated us yet; not blamed
        key = self._macs.get((q, p), False)
        if key is False:
            key = self.link_mac(q, p)
        if key is None:
            return None
        h = key.state.copy()
        h.update(pkt[:-_TAG])
        if not compare_digest(h.digest(), msg.tag):
            self.note(p, "invalid-credential", q, f"bad {kind.__name__} tag")
            if q == self.rsu.name:  # the RSU is the receiver: its own observation
                self.note(p, "invalid-credential", q, f"bad {kind.__name__} tag")
            return None
        return msg

    def witness_content(self: RoundRunner, kind: type, msg: Message, receivers: list) -> bool:
        """The RSU's check of a fresh link frame's contents as it goes on the air from
        ``msg.sender`` to ``receivers`` (the RSU overhears every link). False when no
        receiver may use it: a value its slot's owner did not sign this round (forged-value),
        or a decision that the echoes on the air cannot support (false-decision). Different
        contents to different receivers in one step is equivocation (noted; each receiver
        still uses its own copy, it cannot tell)."""
        a, entries, rsu = msg.sender, msg.entries, self.rsu.name
        if kind is not BaMessage and self.entry_ids(entries, self.names) is None:
            # an echo or vote lists exactly the round's senders, in order: padded, short
            # or reordered lists are malformed on the air, whoever receives them
            self.note(a, "malformed", rsu, f"{kind.__name__} does not list the round's senders")
            return False
        key = (kind, getattr(msg, "phase", 0), getattr(msg, "step", 0), a)
        first = self._said.setdefault(key, entries)
        if first is not entries and first != entries:
            self.note(a, "equivocation", rsu, f"different {kind.__name__} contents per receiver")
        hit = self._content.get(id(entries))
        if hit is None or hit[0] is not entries:
            hit = self._content[id(entries)] = (entries, self._content_ok(kind, a, entries))
        if hit[1] and kind is EchoMessage:
            ids = self.entry_ids(entries, self.names)
            if ids is not None:
                idx = self.idx
                cols = [iq for q in receivers if (iq := idx.get(q)) is not None]
                self.echo_on_air[self.idx[a], cols] = ids
        return hit[1]

    def _content_ok(self: RoundRunner, kind: type, a: str, entries: tuple) -> bool:
        owner, rsu = self.owner, self.rsu.name
        for e in entries:
            v = e[1]
            if v is not None and owner.get(v) != e[0]:
                self.note(
                    a, "forged-value", rsu, f"{kind.__name__} value for {e[0]!r} not signed by it"
                )
                return False
        if kind is VoteMessage and any(e[2] for e in entries):
            ids = self.entry_ids(entries, self.names)
            if ids is None:
                return True  # malformed: noted where votes are read
            ia = self.idx[a]
            decided = np.array([e[2] for e in entries], bool)
            heard = self.echo_on_air[:, ia, :] == ids  # (sender, slot): echoed a's value to a
            # its own echo counts once (row ia is what a sent itself: nothing, -1)
            support = 1 + heard.sum(axis=0) - heard[ia]
            if (
                not self.cfg.weakly_one_step
                or (decided & (support < self.cfg.decide_threshold)).any()
            ):  # (without n > 5t nobody decides in one step)
                self.note(a, "false-decision", rsu, "decided a value the echoes cannot support")
                return False
        return True

    def witness_unkeyed(self: RoundRunner, kind: type, msg: Message, q: str) -> None:
        """An all-zero 'no key yet' tag from a sender that provably holds q's key: its echo
        on the air lists q's signed report (which carries q's token and key), or q is the RSU
        (every token bundle carries the RSU's key)."""
        a = msg.sender
        holds = q == self.rsu.name and self.p.members[a].rsu_kx_pub is not None
        if not holds and q in self.idx:
            iq = self.idx[q]
            if kind is EchoMessage:
                holds = any(e[0] == q and e[1] is not None for e in msg.entries)
            else:
                holds = bool((self.echo_on_air[self.idx[a], :, iq] > 0).any())
        if holds:
            self.note(a, "unkeyed-frame", self.rsu.name, f"{kind.__name__} to {q} untagged")

    def _blame_frame(self: RoundRunner, msg, kind: type, p: str, q: str, delivered: bool) -> None:
        """Evidence for a frame that is undecodable, of the wrong type, or not fresh from p."""
        rsu = self.rsu.name
        if type(msg) is not kind:
            self.note(p, "malformed", rsu, f"undecodable {kind.__name__} to {q}")
            if delivered:
                self.note(p, "malformed", q, f"undecodable {kind.__name__}")
        else:
            self.note(p, "replay", rsu, f"{kind.__name__} to {q} not fresh from {p}")
            if delivered:
                self.note(p, "replay", q, f"{kind.__name__} not fresh from {p}")

    def send_all(
        self: RoundRunner, a: str, receivers: list[str], frames: list[bytes], sent: Sent
    ) -> list[tuple[str, bytes]] | zip:
        """Put a's frames on the air (through its transmit faults); (receiver, packet) pairs."""
        if not self.hooks.get(a):
            self.tx.extend(zip(repeat(self.round), repeat(a), receivers, frames))
            sent.complete.add(a)
            return zip(receivers, frames, strict=True)
        out = []
        for q, fr in zip(receivers, frames, strict=True):
            pkt = self.emit(a, q, fr)
            if pkt is not None:
                sent.pairs.add((a, q))
                out.append((q, pkt))
        return out

    def link_phase(
        self: RoundRunner,
        kind: type,
        build,
        send_time: dict[str, float],
        deadline: float,
        to_rsu: bool,
    ) -> dict[str, list[tuple[float, int, tuple]]]:
        """Send one MAC'd frame per link from every participant; return what each receiver
        accepts in time, as (arrival, sender index, entries) (the entries tuple is shared by
        every copy of a sender's frame: no per-frame object outlives the check).

        Frames that go on the air exactly as their sender built them (the same object) take a
        shortcut with the same outcome as ``link_frame``: they differ only in receiver name and
        tag, so the witness's parse of the sender's first frame stands for all of them, and the
        receiver's tag computation is the sender's one when both hold the same key (a MAC is a
        pure function of key and bytes; with different keys it is computed)."""
        delays = self.channel.draw(self.p.rng).tolist()
        rsu = self.rsu.name
        names = self.names
        got: dict[str, list] = {q: [] for q in (*names, rsu)}
        sent = Sent()
        check = self.link_frame
        lookup = self.p.decoder.lookup
        rnd = self.round
        tx = self.tx
        table = self.link_table()
        for ia, a in enumerate(names):
            receivers, cols, enc, keys, rkeys, same = table[ia]
            if not to_rsu:  # the RSU is the last receiver of every row
                receivers, enc = receivers[:-1], enc[:-1]
            if not receivers:
                continue
            template = build(a)
            row, t0 = delays[ia], send_time[a]
            # the parse of the sender's first frame, as the witness reads it: ``frames[0]`` is
            # ``encode`` of the template to receivers[0] with its tag, and encode/decode
            # round-trip exactly, so the template (a fresh message from a, this round) stands
            # for it; the entries are the common contents of every frame built here
            first = template
            entries = template.entries
            if not self.hooks.get(a):  # every frame goes on the air exactly as built
                code, common, heads, tags = sealed_heads(template, receivers, enc, keys)
                tx.add_links(rnd, a, receivers, enc, code, common, tags)
                sent.complete.add(a)
                if not self.witness_content(kind, first, receivers):
                    continue  # not acceptable content: no receiver takes it
                for j, q in enumerate(receivers):
                    arr = t0 + row[cols[j]]
                    tag = tags[j]
                    if same[j] and arr <= deadline and tag != _NO_KEY:
                        got[q].append((arr, ia, entries))  # ``_copy_accepted``'s common case
                    elif self._copy_accepted(
                        kind, a, q, first, tag, heads[j], same[j], rkeys[j], arr > deadline
                    ):
                        got[q].append((arr, ia, entries))
                continue
            heads, tags, frames = sealed_links(template, receivers, enc, keys)
            on_air = list(self._put_on_air(a, receivers, frames, sent))
            if entries is not None:  # the witness reads the sender's common contents once
                same_bytes = [q for j, q, pkt in on_air if pkt is frames[j]]
                if same_bytes and not self.witness_content(kind, first, same_bytes):
                    entries = None  # not acceptable content: no receiver takes it
                    on_air = [x for x in on_air if x[2] is not frames[x[0]]]
            for j, q, pkt in on_air:
                arr = t0 + row[cols[j]]
                if entries is None or pkt is not frames[j]:
                    msg = check(pkt, kind, a, q, arr <= deadline)
                    if len(pkt) > self.link_bound:
                        continue  # malformed (noted), never parsed
                    seen = lookup(pkt)
                    fresh = (
                        type(seen) is kind
                        and seen.sender == a
                        and seen.round == rnd
                        and seen.receiver == q
                    )
                    if fresh and seen.tag == _NO_KEY:
                        self.witness_unkeyed(kind, seen, q)
                    if fresh and self.witness_content(kind, seen, [q]) and msg is not None:
                        got[q].append((arr, ia, msg.entries))
                    continue
                late = arr > deadline
                if self._copy_accepted(
                    kind, a, q, first, tags[j], heads[j], same[j], rkeys[j], late
                ):
                    got[q].append((arr, ia, entries))
        self.witness_missing(sent, names, names + ((rsu,) if to_rsu else ()), kind.__name__)
        return got

    def _copy_accepted(
        self: RoundRunner, kind: type, a: str, q: str, first, tag, head, same: bool, own, late: bool
    ) -> bool:
        """Whether receiver q takes its copy of a's frame built by ``link_phase``'s shortcut:
        the checks of ``link_frame`` after the parse (no key yet, deadline, tag), in its order.
        The tag is the sender's own when both hold the same key, else computed with q's key."""
        if tag == _NO_KEY:
            # the sender had not authenticated us yet (not blamed), unless it had
            self.witness_unkeyed(kind, first, q)
            return False
        if late:
            return False
        if not same:  # the receiver does not hold the sender's key: compute
            if own is None:
                return False
            if not own.ok(head, tag):
                self.note(a, "invalid-credential", q, f"bad {kind.__name__} tag")
                if q == self.rsu.name:  # as link_frame: the RSU's own observation too
                    self.note(a, "invalid-credential", q, f"bad {kind.__name__} tag")
                return False
        return True

    def link_table(self: RoundRunner) -> list[tuple[list, ...]]:
        """Per participant a (in ``names`` order), over its receivers (the other participants,
        then the RSU): receiver names, channel columns, encoded names, a's MACs to them, their
        MACs for a, and whether both sides hold the same key."""
        table = self._link_table
        if table is not None:
            return table
        rsu, index, names, macs = self.rsu.name, self.channel.index, self.names, self._macs
        mac_for, members = self.p.link_keys.mac_for, self.p.members
        peer_tokens = self.p.peer_tokens
        # the table is a pure function of the roster and of the X25519 keys each side holds
        # for the other (MACs are derived from those alone): kept across rounds while they stay
        rsu_pubs = self.rsu.kx_pubs
        signature = (
            names,
            rsu,
            self.rsu.kx_pub,
            tuple(
                (
                    members[a].credential.public.kx_pub,
                    members[a].rsu_kx_pub,
                    rsu_pubs.get(a),
                    tuple(
                        None if (tok := peer_tokens[a].get(q)) is None else tok.kx_pub
                        for q in names
                    ),
                )
                for a in names
            ),
        )
        kept = self.p.link_table_cache
        if kept is not None and kept[0] == signature:
            table = self._link_table = kept[1]
            return table
        rows = []
        for a in names:
            rs = [q for q in names if q != a]
            rs.append(rsu)
            m, toks, keys = members[a], peer_tokens[a], []
            own_key, own_pub = m.kx_key, m.credential.public.kx_pub
            for q in rs:  # ``_link_mac(a, q)``, inlined
                k = macs.get((a, q), False)
                if k is False:
                    if q == rsu:
                        pub = m.rsu_kx_pub
                    else:
                        tok = toks.get(q)
                        pub = tok.kx_pub if tok is not None else None
                    k = macs[a, q] = None if pub is None else mac_for(own_key, own_pub, a, pub, q)
                keys.append(k)
            rows.append((rs, [index[q] for q in rs], [name_bytes(q) for q in rs], keys))
        table = self._link_table = []
        for a, (rs, cols, enc, keys) in zip(names, rows, strict=True):
            rkeys = [self.link_mac(q, a) for q in rs]
            same = [
                k is not None and r is not None and k.key == r.key
                for k, r in zip(keys, rkeys, strict=True)
            ]
            table.append((rs, cols, enc, keys, rkeys, same))
        self.p.link_table_cache = (signature, table)
        return table

    def _put_on_air(
        self: RoundRunner, a: str, receivers: list[str], frames: list[bytes], sent: Sent
    ):
        """``send_all`` with each packet's receiver position: (j, receiver, packet)."""
        if not self.hooks.get(a):
            self.tx.extend(zip(repeat(self.round), repeat(a), receivers, frames))
            sent.complete.add(a)
            return zip(range(len(receivers)), receivers, frames, strict=True)
        out = []
        for j, (q, fr) in enumerate(zip(receivers, frames, strict=True)):
            pkt = self.emit(a, q, fr)
            if pkt is not None:
                sent.pairs.add((a, q))
                out.append((j, q, pkt))
        return out


def sealed_heads(
    template: Message, receivers: list[str], enc: list[bytes], keys: list
) -> tuple[int, bytes, list[bytes], list[bytes]]:
    """``template``'s frame to each receiver without building it: (type code, common part,
    heads, tags), heads without the tag (what it authenticates), the frame to receiver j
    ``heads[j] + tags[j]``; ``enc`` the receivers' encoded names, ``keys`` the sender's MACs
    to them (None: the "no key yet" tag; it may hold more, the extras unused). The bytes of
    ``link_frames``, encoded once (``WireLog.add_links`` keeps them as code, common, tags)."""
    code, common = link_common(template)
    size = len(common) + _TAG
    if size + max(map(len, enc), default=0) + _HEAD > MAX_MESSAGE:
        link_heads(template, receivers)  # raises the precise error
    pack = _PACK
    heads = [pack(MAGIC, VERSION, code, len(name) + size) + name + common for name in enc]
    tags = []
    for head, k in zip(heads, keys, strict=False):  # ``k.tag(head)``, inlined
        if k is None:
            tags.append(_NO_KEY)
        else:
            h = k.state.copy()
            h.update(head)
            tags.append(h.digest())
    return code, common, heads, tags


def sealed_links(
    template: Message, receivers: list[str], enc: list[bytes], keys: list
) -> tuple[list[bytes], list[bytes], list[bytes]]:
    """``sealed_heads`` with the frames built: (heads, tags, frames)."""
    _, _, heads, tags = sealed_heads(template, receivers, enc, keys)
    return heads, tags, [head + tag for head, tag in zip(heads, tags, strict=True)]


class Sent:
    """Which links a phase put a frame on: whole senders (no faults) and single pairs."""

    __slots__ = ("complete", "pairs")

    def __init__(self) -> None:
        self.complete: set[str] = set()
        self.pairs: set[tuple[str, str]] = set()

    def __contains__(self, link: tuple[str, str]) -> bool:
        return link[0] in self.complete or link in self.pairs
