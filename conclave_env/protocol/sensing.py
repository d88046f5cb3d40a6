"""The sensing phase: every participant broadcasts its signed report with credential and token.

Each receiver checks what arrives before the deadline; the RSU witnesses every copy. A packet
is parsed and hashed once however many observers check it, and each distinct (message,
observer keys) pair is verified once (SensingChecker caches by digest).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping

from conclave_env.protocol.crypto import sign
from conclave_env.protocol.linkauth import emit
from conclave_env.protocol.round import RoundState, Sent
from conclave_env.protocol.wire import ProtocolError, RoundToken, SensingMessage, seal

_ZERO_TOKEN = RoundToken("?", 0, bytes(16), bytes(32), bytes(32), bytes(32), 0.0, bytes(64))


def _seal_hooked(rnd: int, sender: str, cred, tok, report, key) -> tuple[bytes, bytes] | None:
    """(frame, digest) of the sensing message a participant's hooks (a hostile insider's own
    code) made of its credential and token, signed with its own key; None if no frame can
    carry it (a field no encoding has: NaN, out of range, the wrong type or length, no
    credential), in which case nothing is sent and the round sees the message missing."""
    try:
        msg = SensingMessage(rnd, sender, cred.public, tok, report, bytes(64))
        return seal(msg, lambda d: sign(key, b"sensing", d))
    except (ProtocolError, TypeError, ValueError, AttributeError, OverflowError):
        return None


def sensing(state: RoundState) -> None:
    """Every participant signs and broadcasts its report; each receiver checks what arrives
    by the deadline, the RSU every copy on the air.

    Reads the reports, hooks, members' credentials and tokens. Writes ``accepted`` (per
    receiver the value id it took per slot), ``signed_by`` (digest -> the slot owner that
    validly signed it, as the RSU saw on the air), ``echo_time`` (when each one echoes),
    ``report_of``, the receivers' peer tokens, the wire log and the evidence."""
    proto, names, n = state.protocol, state.participants, state.n
    members, peer_tokens, intern = proto.members, proto.peer_tokens, state.intern
    delays = state.channel.draw(proto.rng).tolist()
    deadline = state.channel_config.sensing_timeout_s
    rsu = state.rsu.name
    acc = state.accepted
    arrive: dict[str, list[float]] = {q: [] for q in names}
    sent = Sent()
    rsu_valid: dict[str, set[bytes]] = {q: set() for q in names}
    tx, rnd, verdict, note = state.transmissions, state.round, sensing_verdict, state.note
    data = None  # the last frame sealed (a lone participant's, for the RSU)
    for ia, a in enumerate(names):
        m = members[a]
        cred, tok = m.credential, m.token or _ZERO_TOKEN
        hooks = state.hooks.get(a, ())
        for f in hooks:
            cred = f.tamper_credential(a, cred, proto.minter)
            tok = f.tamper_token(a, tok, dict(m.archive))
        report = state.reports[a]
        if hooks:
            sealed = _seal_hooked(rnd, a, cred, tok, report, m.sign_key)
            if sealed is None:  # no frame can carry what the hooks made: nothing is sent
                continue
            data, digest = sealed
            # receivers parse the frame (no memo entry): they hold what the wire carries,
            # never the hook's own objects
        else:
            msg = SensingMessage(rnd, a, cred.public, tok, report, bytes(64))
            data, digest = seal(msg, lambda d, k=m.sign_key: sign(k, b"sensing", d))
            # ``data`` is ``encode`` of ``msg`` with its signature: its parse is that
            # message (encode/decode round-trip exactly), so the frame is not parsed back
            state.sensing_parses[id(data)] = (
                data,
                SensingMessage(rnd, a, msg.credential, tok, report, data[-64:]),
                digest,
            )
        state.report_of[digest] = report
        state.sealed_frames[id(data)] = (data, digest)  # seal hashed the frame already
        acc[a][a] = intern(digest)
        row = delays[ia]
        if not hooks:
            # every copy is ``data``: the witness's verdict is the same for all of them,
            # and a receiver's depends only on the round key it holds for the token's
            # epoch (the check is cached by it): computed once per distinct key
            sent.complete.add(a)
            tx.extend([(rnd, a, q, data) for q in names if q != a])
            got, witnessed = verdict(state, data, a, rsu, state.rsu_round_pubs)
            if witnessed is None and n > 1:
                rsu_valid[a].add(got[1])
            epoch = tok.epoch
            seen: dict = {}
            for iq, q in enumerate(names):
                if q == a:
                    continue
                if witnessed is not None:  # noted once per copy on the air
                    note(a, *witnessed)
                if row[iq] > deadline:
                    continue
                pubs = members[q].round_pubs
                pub = pubs.get(epoch)
                hit = seen.get(pub)
                if hit is None:
                    hit = seen[pub] = verdict(state, data, a, q, pubs)
                got, why = hit
                if why is not None:
                    note(a, why[0], q, why[2])
                else:
                    acc[q][a] = intern(got[1])
                    peer_tokens[q][a] = got[0].token
                    arrive[q].append(row[iq])
            continue
        witnessed = None  # the witness's verdict on ``data`` (the same for every copy)
        for iq, q in enumerate(names):
            if q == a:
                continue
            pkt = emit(state, a, q, data)
            if pkt is None:
                continue
            sent.pairs.add((a, q))
            if pkt is data and witnessed is not None:
                got, why = witnessed
            else:
                got, why = verdict(state, pkt, a, rsu, state.rsu_round_pubs)
                if pkt is data:
                    witnessed = got, why
            if why is not None:
                note(a, *why)
            else:
                rsu_valid[a].add(got[1])
            if row[iq] <= deadline:
                got, why = verdict(state, pkt, a, q, members[q].round_pubs)
                if why is not None:
                    note(a, *why)
                else:
                    acc[q][a] = intern(got[1])
                    peer_tokens[q][a] = got[0].token
                    arrive[q].append(row[iq])
    state.witness_missing(sent, names, names, "sensing")
    if n == 1 and data is not None:  # no peer to send to: the RSU still hears the broadcast
        got, why = verdict(state, data, names[0], rsu, state.rsu_round_pubs)
        if why is None:
            rsu_valid[names[0]].add(got[1])
    for a, ds in rsu_valid.items():
        if len(ds) > 1:
            note(a, "equivocation", rsu, f"{len(ds)} different sensing messages")
    state.signed_by = {d: a for a, ds in rsu_valid.items() for d in ds}
    state.echo_time = {
        q: (max(arrive[q], default=0.0) if len(acc[q]) == n else deadline) for q in names
    }


def sensing_verdict(
    state: RoundState, pkt: bytes, sender: str, observer: str, pubs: Mapping[int, bytes]
) -> tuple:
    """Would ``observer`` (holding round keys ``pubs``) accept ``pkt`` from the link of
    ``sender``? ((message, digest), None) if so, else (None, (reason, observer, detail)): the note
    to make (the caller makes it, once per copy on the air)."""
    memo = state.sensing_parses.get(id(pkt))
    if memo is None or memo[0] is not pkt:
        msg = state.decode(pkt)
        ok = type(msg) is SensingMessage
        # an owner-sealed frame is never here: ``sensing`` put its memo entry in at seal time
        digest = hashlib.sha256(pkt[:-64]).digest() if ok else b""
        memo = (pkt, msg if ok else None, digest)
        state.sensing_parses[id(pkt)] = memo
    _, msg, digest = memo
    if msg is None:
        return None, ("malformed", observer, "undecodable sensing message")
    reason = state.protocol.checker.check(msg, digest, sender, state.round, state.epoch, pubs)
    if reason is not None:
        return None, (reason, observer, f"sensing message (claims {msg.sender!r})")
    sealed = state.sealed_frames.get(id(pkt))
    if sealed is None or sealed[0] is not pkt:  # not the frame its owner sealed: check it
        why = state.report_problems.get(digest, 0)
        if why == 0:
            why = state.report_problems[digest] = state.protocol.validator.problem(msg.report)
        if why is not None:
            return None, ("invalid-report", observer, why)
    state.report_of.setdefault(digest, msg.report)
    return (msg, digest), None
