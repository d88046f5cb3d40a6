"""Link frames on the air: per-link MACs, the witness's and the receiver's checks of a frame,
one MAC'd send phase, and what a participant's transmit faults make of its outgoing frames.

Each link's MAC comes from static X25519 between keys bound to identities by RSU-signed tokens;
it is derived once per pair of keys (protocol-wide) and looked up once per link per round.
Every function here takes the round's ``RoundState`` (round.py) first; the phases (sensing.py,
voting.py, agreement.py) use them.
"""

from __future__ import annotations

from hmac import compare_digest
from itertools import repeat

import numpy as np

from conclave_env.protocol.crypto import NO_KEY_TAG, LinkMac, sign
from conclave_env.protocol.hooks import PacketHistory
from conclave_env.protocol.round import RoundState, Sent
from conclave_env.protocol.wire import (
    HEADER,
    MAGIC,
    MAX_MESSAGE,
    VERSION,
    BaMessage,
    EchoMessage,
    Message,
    ProtocolError,
    VoteMessage,
    link_common,
    link_head,
    link_heads,
    name_bytes,
    seal,
)

_TAG = len(NO_KEY_TAG)
_NO_KEY = NO_KEY_TAG
_PACK = HEADER.pack
_HEAD = HEADER.size


# what encoding a message an insider's hook made may raise: no frame can carry it
_UNENCODABLE = (ProtocolError, TypeError, ValueError, AttributeError, OverflowError, KeyError)
_IMMUTABLE = frozenset((str, bytes, bool, int, type(None)))


# --- a participant's transmit faults ------------------------------------------------------
def emit(state: RoundState, a: str, q: str, pkt: bytes) -> bytes | None:
    """Put a packet on the a->q link, through a's active transmit faults. The wire
    carries bytes: a hook's bytearray or memoryview goes on the air as the bytes it holds
    now (later changes to the insider's buffer never reach anyone), and anything that is
    not bytes at all (a message object, a number, text) is no frame: nothing is sent."""
    for f in state.hooks.get(a, ()):
        out = f.tamper_outgoing(a, q, pkt, history(state, a))
        if type(out) is not bytes:
            if not isinstance(out, bytes | bytearray | memoryview):
                return None
            out = bytes(out)
        pkt = out
    state.transmissions.append((state.round, a, q, pkt))
    return pkt


def history(state: RoundState, sender: str) -> PacketHistory:
    """What ``sender``'s transmit faults may read and re-send: the last round's frames, and
    ``reseal``/``relink``, which seal a message the insider made as the wire would carry it."""
    h = state.histories.get(sender)
    if h is None:
        key = state.protocol.members[sender].sign_key

        def reseal(msg: Message) -> bytes | None:
            try:
                return seal(msg, lambda d: sign(key, b"sensing", d))[0]
            except _UNENCODABLE:
                return None  # no frame can carry it: nothing is sent

        tag = tag_for(state, sender)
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
                return head + tag(msg.receiver, head)
            except _UNENCODABLE:
                return None

        h = state.histories[sender] = PacketHistory(
            state.round,
            state.time,
            state.protocol.last_transcript,
            state.participants,
            reseal,
            relink,
        )
    return h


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


# --- link MACs and the checks of a frame --------------------------------------------------


def link_mac(state: RoundState, own: str, peer: str) -> LinkMac | None:
    """The own->peer MAC, if ``own`` has authenticated ``peer``'s X25519 key."""
    ck = (own, peer)
    hit = state.link_macs.get(ck, False)
    if hit is False:
        hit = state.link_macs[ck] = _link_mac(state, own, peer)
    return hit


def _link_mac(state: RoundState, own: str, peer: str) -> LinkMac | None:
    keys = state.protocol.link_keys
    if own == state.rsu.name:
        pub = state.rsu.kx_pubs.get(peer)
        if pub is None:
            return None
        return keys.mac_for(state.rsu.kx_key, state.rsu.kx_pub, own, pub, peer)
    m = state.protocol.members[own]
    if peer == state.rsu.name:
        pub = m.rsu_kx_pub
    else:
        tok = state.protocol.peer_tokens[own].get(peer)
        pub = tok.kx_pub if tok is not None else None
    if pub is None:
        return None
    return keys.mac_for(m.kx_key, m.credential.public.kx_pub, own, pub, peer)


def tag_for(state: RoundState, sender: str):
    """``tag(receiver, frame)``: ``sender``'s MAC of a frame to ``receiver`` (the all-zero
    "no key yet" tag where it holds no key for it)."""

    def tag(receiver: str, frame: bytes) -> bytes:
        k = link_mac(state, sender, receiver)
        return NO_KEY_TAG if k is None else k.tag(frame)

    return tag


def link_frames(state: RoundState, template: Message, receivers: list[str]) -> list[bytes]:
    """``encode_link(template, receivers, tag_for(state, sender))``."""
    sender = template.sender
    out = []
    for q, head in zip(receivers, link_heads(template, receivers), strict=True):
        k = link_mac(state, sender, q)
        out.append(head + (NO_KEY_TAG if k is None else k.tag(head)))
    return out


def link_frame(
    state: RoundState, pkt: bytes, kind: type, a: str, q: str, delivered: bool
) -> Message | None:
    """Check a MAC'd frame on the a->q link: as the RSU witness sees it (format and
    freshness; it cannot check a tag meant for someone else) and, if ``delivered``, as the
    receiver sees it (tag included). Returns the message if the receiver accepts it.
    Both share one parse and one set of format checks."""
    if state.oversized(pkt, kind, a, q):
        return None
    msg = state.decoder.lookup(pkt)
    if type(msg) is not kind or msg.sender != a or msg.round != state.round or msg.receiver != q:
        _blame_frame(state, msg, kind, a, q, delivered)
        return None
    if not delivered or msg.tag == NO_KEY_TAG:
        return None  # a NO_KEY tag: the sender had not authenticated us yet; not blamed
    key = state.link_macs.get((q, a), False)
    if key is False:
        key = link_mac(state, q, a)
    if key is None:
        return None
    h = key.state.copy()
    h.update(pkt[:-_TAG])
    if not compare_digest(h.digest(), msg.tag):
        state.note(a, "invalid-credential", q, f"bad {kind.__name__} tag")
        if q == state.rsu.name:  # the RSU is the receiver: its own observation
            state.note(a, "invalid-credential", q, f"bad {kind.__name__} tag")
        return None
    return msg


def witness_content(state: RoundState, kind: type, msg: Message, receivers: list) -> bool:
    """The RSU's check of a fresh link frame's contents as it goes on the air from
    ``msg.sender`` to ``receivers`` (the RSU overhears every link). False when no
    receiver may use it: a value its slot's owner did not sign this round (forged-value),
    or a decision that the echoes on the air cannot support (false-decision). Different
    contents to different receivers in one step is equivocation (noted; each receiver
    still uses its own copy, it cannot tell)."""
    a, entries, rsu = msg.sender, msg.entries, state.rsu.name
    if kind is not BaMessage and state.entry_ids(entries, state.participants) is None:
        # an echo or vote lists exactly the round's senders, in order: padded, short
        # or reordered lists are malformed on the air, whoever receives them
        state.note(a, "malformed", rsu, f"{kind.__name__} does not list the round's senders")
        return False
    key = (kind, getattr(msg, "phase", 0), getattr(msg, "step", 0), a)
    first = state.first_contents.setdefault(key, entries)
    if first is not entries and first != entries:
        state.note(a, "equivocation", rsu, f"different {kind.__name__} contents per receiver")
    hit = state.content_verdicts.get(id(entries))
    if hit is None or hit[0] is not entries:
        hit = state.content_verdicts[id(entries)] = (entries, _content_ok(state, kind, a, entries))
    if hit[1] and kind is EchoMessage:
        ids = state.entry_ids(entries, state.participants)
        if ids is not None:
            idx = state.index_of
            cols = [iq for q in receivers if (iq := idx.get(q)) is not None]
            state.echo_on_air[state.index_of[a], cols] = ids
    return hit[1]


def _content_ok(state: RoundState, kind: type, a: str, entries: tuple) -> bool:
    owner, rsu = state.signed_by, state.rsu.name
    for e in entries:
        v = e[1]
        if v is not None and owner.get(v) != e[0]:
            state.note(
                a, "forged-value", rsu, f"{kind.__name__} value for {e[0]!r} not signed by it"
            )
            return False
    if kind is EchoMessage:
        _witness_echo_omission(state, a, entries)
    if kind is VoteMessage:
        _witness_vote_omission(state, a, entries)
    if kind is VoteMessage and any(e[2] for e in entries):
        ids = state.entry_ids(entries, state.participants)
        if ids is None:
            return True  # malformed: noted where votes are read
        ia = state.index_of[a]
        decided = np.array([e[2] for e in entries], bool)
        heard = state.echo_on_air[:, ia, :] == ids  # (sender, slot): echoed a's value to a
        # its own echo counts once (row ia is what a sent itself: nothing, -1)
        support = 1 + heard.sum(axis=0) - heard[ia]
        if (
            not state.bosco.weakly_one_step
            or (decided & (support < state.bosco.decide_threshold)).any()
        ):  # (without n > 5t nobody decides in one step)
            state.note(a, "false-decision", rsu, "decided a value the echoes cannot support")
            return False
    return True


def _witness_echo_omission(state: RoundState, a: str, entries: tuple) -> None:
    """An echo that says "nothing" for a slot whose sensing message the RSU saw delivered
    to the echoer in time and accepted by it (``accepted``: the RSU overhears every frame
    and its acknowledgement): the value due there is known, so the omission is provable."""
    if not state.hooks.get(a):
        return  # built by the round's own code from ``own_values``: nothing omitted
    due = state.own_values.get(a)
    ids = state.entry_ids(entries, state.participants)
    if due is None or ids is None:
        return  # malformed: noted by the caller
    omitted = (ids == 0) & (due != 0)
    if omitted.any():
        slots = [s for s, x in zip(state.participants, omitted.tolist(), strict=True) if x]
        what = f"echo says nothing for {', '.join(slots)}, whose sensing message it received"
        state.note(a, "deviation", state.rsu.name, what)


def _witness_vote_omission(state: RoundState, a: str, entries: tuple) -> None:
    """A vote "undecided" on a slot where the echoes the RSU saw delivered to the voter in
    time decide it (its Bosco step, ``bosco_decided``, is a function of those echoes and of
    its own accepted set, which the RSU knows): the decision due is known, so the omission
    is provable. Without Bosco's n > 5t nobody decides in one step, and nothing is due."""
    if not state.hooks.get(a):
        return  # built by the round's own code from ``bosco_decided``: nothing omitted
    due = state.bosco_decided.get(a)
    if due is None or len(entries) != len(due) or not due.any():
        return
    flags = np.array([e[2] for e in entries], bool)
    omitted = due & ~flags
    if omitted.any():
        slots = [s for s, x in zip(state.participants, omitted.tolist(), strict=True) if x]
        what = f"vote undecided on {', '.join(slots)}, which the echoes it received decide"
        state.note(a, "deviation", state.rsu.name, what)


def witness_unkeyed(state: RoundState, kind: type, msg: Message, q: str) -> None:
    """An all-zero 'no key yet' tag from a sender that provably holds q's key: its echo
    on the air lists q's signed report (which carries q's token and key), or q is the RSU
    (every token bundle carries the RSU's key)."""
    a = msg.sender
    holds = q == state.rsu.name and state.protocol.members[a].rsu_kx_pub is not None
    if not holds and q in state.index_of:
        iq = state.index_of[q]
        if kind is EchoMessage:
            holds = any(e[0] == q and e[1] is not None for e in msg.entries)
        else:
            holds = bool((state.echo_on_air[state.index_of[a], :, iq] > 0).any())
    if holds:
        state.note(a, "unkeyed-frame", state.rsu.name, f"{kind.__name__} to {q} untagged")


def _blame_frame(state: RoundState, msg, kind: type, a: str, q: str, delivered: bool) -> None:
    """Evidence for a frame that is undecodable, of the wrong type, or not fresh from a."""
    rsu = state.rsu.name
    if type(msg) is not kind:
        state.note(a, "malformed", rsu, f"undecodable {kind.__name__} to {q}")
        if delivered:
            state.note(a, "malformed", q, f"undecodable {kind.__name__}")
    else:
        state.note(a, "replay", rsu, f"{kind.__name__} to {q} not fresh from {a}")
        if delivered:
            state.note(a, "replay", q, f"{kind.__name__} not fresh from {a}")


def send_all(
    state: RoundState, a: str, receivers: list[str], frames: list[bytes], sent: Sent
) -> list[tuple[str, bytes]] | zip:
    """Put a's frames on the air (through its transmit faults); (receiver, packet) pairs."""
    if not state.hooks.get(a):
        state.transmissions.extend(zip(repeat(state.round), repeat(a), receivers, frames))
        sent.complete.add(a)
        return zip(receivers, frames, strict=True)
    out = []
    for q, fr in zip(receivers, frames, strict=True):
        pkt = emit(state, a, q, fr)
        if pkt is not None:
            sent.pairs.add((a, q))
            out.append((q, pkt))
    return out


def link_phase(
    state: RoundState,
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
    delays = state.channel.draw(state.protocol.rng).tolist()
    rsu = state.rsu.name
    names = state.participants
    got: dict[str, list] = {q: [] for q in (*names, rsu)}
    sent = Sent()
    lookup = state.decoder.lookup
    rnd = state.round
    tx = state.transmissions
    table = link_table(state)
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
        if not state.hooks.get(a):  # every frame goes on the air exactly as built
            code, common, heads, tags = sealed_heads(template, receivers, enc, keys)
            tx.add_links(rnd, a, receivers, enc, code, common, tags)
            sent.complete.add(a)
            if not witness_content(state, kind, first, receivers):
                continue  # not acceptable content: no receiver takes it
            for j, q in enumerate(receivers):
                arr = t0 + row[cols[j]]
                tag = tags[j]
                if same[j] and arr <= deadline and tag != _NO_KEY:
                    got[q].append((arr, ia, entries))  # ``copy_accepted``'s common case
                elif copy_accepted(
                    state, kind, a, q, first, tag, heads[j], same[j], rkeys[j], arr > deadline
                ):
                    got[q].append((arr, ia, entries))
            continue
        heads, tags, frames = sealed_links(template, receivers, enc, keys)
        on_air = list(_put_on_air(state, a, receivers, frames, sent))
        if entries is not None:  # the witness reads the sender's common contents once
            same_bytes = [q for j, q, pkt in on_air if pkt is frames[j]]
            if same_bytes and not witness_content(state, kind, first, same_bytes):
                entries = None  # not acceptable content: no receiver takes it
                on_air = [x for x in on_air if x[2] is not frames[x[0]]]
        for j, q, pkt in on_air:
            arr = t0 + row[cols[j]]
            if entries is None or pkt is not frames[j]:
                msg = link_frame(state, pkt, kind, a, q, arr <= deadline)
                if len(pkt) > state.link_bound:
                    continue  # malformed (noted), never parsed
                seen = lookup(pkt)
                fresh = (
                    type(seen) is kind
                    and seen.sender == a
                    and seen.round == rnd
                    and seen.receiver == q
                )
                if fresh and seen.tag == _NO_KEY:
                    witness_unkeyed(state, kind, seen, q)
                if fresh and witness_content(state, kind, seen, [q]) and msg is not None:
                    got[q].append((arr, ia, msg.entries))
                continue
            late = arr > deadline
            if copy_accepted(state, kind, a, q, first, tags[j], heads[j], same[j], rkeys[j], late):
                got[q].append((arr, ia, entries))
    state.witness_missing(sent, names, names + ((rsu,) if to_rsu else ()), kind.__name__)
    return got


def copy_accepted(
    state: RoundState, kind: type, a: str, q: str, first, tag, head, same: bool, own, late: bool
) -> bool:
    """Whether receiver q takes its copy of a's frame built by ``link_phase``'s shortcut:
    the checks of ``link_frame`` after the parse (no key yet, deadline, tag), in its order.
    The tag is the sender's own when both hold the same key, else computed with q's key."""
    if tag == _NO_KEY:
        # the sender had not authenticated us yet (not blamed), unless it had
        witness_unkeyed(state, kind, first, q)
        return False
    if late:
        return False
    if not same:  # the receiver does not hold the sender's key: compute
        if own is None:
            return False
        if not own.ok(head, tag):
            state.note(a, "invalid-credential", q, f"bad {kind.__name__} tag")
            if q == state.rsu.name:  # as link_frame: the RSU's own observation too
                state.note(a, "invalid-credential", q, f"bad {kind.__name__} tag")
            return False
    return True


def link_table(state: RoundState) -> list[tuple[list, ...]]:
    """Per participant a (in ``names`` order), over its receivers (the other participants,
    then the RSU): receiver names, channel columns, encoded names, a's MACs to them, their
    MACs for a, and whether both sides hold the same key."""
    table = state.link_rows
    if table is not None:
        return table
    rsu, index, names = state.rsu.name, state.channel.index, state.participants
    macs = state.link_macs
    mac_for, members = state.protocol.link_keys.mac_for, state.protocol.members
    peer_tokens = state.protocol.peer_tokens
    # the table is a pure function of the roster and of the X25519 keys each side holds
    # for the other (MACs are derived from those alone): kept across rounds while they stay
    rsu_pubs = state.rsu.kx_pubs
    signature = (
        names,
        rsu,
        state.rsu.kx_pub,
        tuple(
            (
                members[a].credential.public.kx_pub,
                members[a].rsu_kx_pub,
                rsu_pubs.get(a),
                tuple(
                    None if (tok := peer_tokens[a].get(q)) is None else tok.kx_pub for q in names
                ),
            )
            for a in names
        ),
    )
    kept = state.protocol.link_table_cache
    if kept is not None and kept[0] == signature:
        table = state.link_rows = kept[1]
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
    table = state.link_rows = []
    for a, (rs, cols, enc, keys) in zip(names, rows, strict=True):
        rkeys = [link_mac(state, q, a) for q in rs]
        same = [
            k is not None and r is not None and k.key == r.key
            for k, r in zip(keys, rkeys, strict=True)
        ]
        table.append((rs, cols, enc, keys, rkeys, same))
    state.protocol.link_table_cache = (signature, table)
    return table


def _put_on_air(state: RoundState, a: str, receivers: list[str], frames: list[bytes], sent: Sent):
    """``send_all`` with each packet's receiver position: (j, receiver, packet)."""
    if not state.hooks.get(a):
        state.transmissions.extend(zip(repeat(state.round), repeat(a), receivers, frames))
        sent.complete.add(a)
        return zip(range(len(receivers)), receivers, frames, strict=True)
    out = []
    for j, (q, fr) in enumerate(zip(receivers, frames, strict=True)):
        pkt = emit(state, a, q, fr)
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
