"""The agreement phase: phase king for the senders in the RSU's directive, over the same MAC'd
links, with the RSU's check of each BA frame against the step's rule."""

from __future__ import annotations

import numpy as np

from conclave_env.protocol.crypto import NO_KEY_TAG
from conclave_env.protocol.linkauth import (
    copy_accepted,
    link_frame,
    link_frames,
    link_table,
    sealed_heads,
    send_all,
    witness_content,
    witness_unkeyed,
)
from conclave_env.protocol.phase_king import NO_VALUE, king_of, phase_king
from conclave_env.protocol.round import RoundState, Sent
from conclave_env.protocol.wire import BaMessage


def agreement(state: RoundState) -> None:
    """Phase king (t + 1 phases of three steps) over the slots in the directive; every other
    slot keeps its Bosco value.

    Reads ``bosco_value``, ``ba_senders`` and ``ba_slots``. Writes ``views`` (each
    participant's final value id per slot; a participant that holds no verified directive
    keeps its Bosco values), the wire log and the evidence."""
    names, n = state.participants, state.n
    state.views = {q: state.bosco_value[q].copy() for q in names}
    s_names = state.ba_senders
    if not s_names:
        return
    cols = [state.index_of[s] for s in s_names]
    inputs = np.stack([state.bosco_value[q][cols] for q in names])
    pos = {s: j for j, s in enumerate(s_names)}
    lookup = state.decoder.lookup
    table = link_table(state)
    timeout = state.channel_config.ba_step_timeout_s

    def exchange(phase: int, step: int, out: np.ndarray) -> np.ndarray:
        delays = state.channel.draw(state.protocol.rng).tolist()
        recv = np.full((n, n, len(cols)), NO_VALUE, np.int64)
        sent = Sent()
        speakers = [king_of(phase, n)] if step == 3 else range(n)
        for ia in speakers:
            a = names[ia]
            recv[ia, ia] = out[ia]
            entries = tuple(
                (s, state.value_of[v])
                for s, v in zip(s_names, out[ia].tolist(), strict=True)
                if v >= 0
            )
            template = BaMessage(state.round, a, "", phase, step, entries, b"")
            if not state.hooks.get(a):
                _ba_unhooked(state, template, ia, out[ia], delays[ia], timeout, table, recv)
                sent.complete.add(a)
                continue
            others = [q for q in names if q != a]
            frames = link_frames(state, template, others)
            for q, pkt in send_all(state, a, others, frames, sent):
                ok = delays[ia][state.index_of[q]] <= state.channel_config.ba_step_timeout_s
                msg = link_frame(state, pkt, BaMessage, a, q, ok)
                if len(pkt) > state.link_bound:
                    continue  # malformed (noted), never parsed
                seen = lookup(pkt)
                if not (
                    type(seen) is BaMessage
                    and seen.sender == a
                    and seen.round == state.round
                    and seen.receiver == q
                ):
                    continue  # blamed by link_frame (malformed or replay)
                if seen.phase != phase or seen.step != step:
                    state.note(
                        a,
                        "deviation",
                        state.rsu.name,
                        f"BA frame to {q} of phase {seen.phase} step {seen.step} "
                        f"in phase {phase} step {step}",
                    )
                    continue
                if seen.tag == NO_KEY_TAG:
                    witness_unkeyed(state, BaMessage, seen, q)
                if not witness_content(state, BaMessage, seen, [q]):
                    continue
                if seen.entries != template.entries:
                    witness_deviation(state, a, q, phase, step, seen.entries, template.entries)
                if msg is None:
                    continue
                row = recv[state.index_of[q], ia]
                for s, v in msg.entries:
                    j = pos.get(s)
                    if j is not None:
                        row[j] = state.intern(v)
        state.witness_missing(sent, [names[i] for i in speakers], names, f"BA step {step}")
        return recv

    final = phase_king(state.bosco, inputs, exchange)
    for iq, q in enumerate(names):
        if state.ba_slots[q]:
            state.views[q][cols] = final[iq]


def witness_deviation(
    state: RoundState, a: str, q: str, phase: int, step: int, sent: tuple, due: tuple
) -> None:
    """The RSU's check of a BA frame against the step's rule. Each participant's BA state
    is a function of its Bosco value and of the frames it accepted by each deadline, which
    the RSU knows (it overhears every frame and every acknowledgement), so the value,
    proposal or king value due from ``a`` in this step (``due``) is known: anything else,
    an omitted proposal included, is a provable deviation."""
    due_slots = {s for s, _ in due}
    sent_slots = [s for s, _ in sent]
    if set(sent_slots) < due_slots and all(e in due for e in sent):
        what = "omits values due"
    elif len(sent_slots) != len(set(sent_slots)) or not set(sent_slots) <= due_slots:
        what = "lists slots not due"
    else:
        what = "carries values other than due"
    state.note(a, "deviation", state.rsu.name, f"BA phase {phase} step {step} to {q} {what}")


def _ba_unhooked(
    state: RoundState,
    template: BaMessage,
    ia: int,
    ids: np.ndarray,
    delays: list[float],
    timeout: float,
    table: list,
    recv: np.ndarray,
) -> None:
    """One BA step's frames of a sender without transmit faults, all put on the air
    exactly as built: the outcome of the reference path (parse, witness, tag check,
    re-interning the entries) in one pass. The template stands for every frame's parse
    (encode/decode round-trip exactly; the frames differ only in receiver and tag), the
    witness's content verdict is the same for every copy (one entries object), a
    receiver holding the sender's key computes the sender's tag, and the entries' value
    ids are ``ids`` itself (each value is interned once), so an accepting receiver's row
    is ``ids``. Notes come in the reference order."""
    receivers, cols, enc, keys, rkeys, same = table[ia]
    receivers, enc = receivers[:-1], enc[:-1]  # the RSU (last) is no party to agreement
    a, kind = template.sender, BaMessage
    code, common, heads, tags = sealed_heads(template, receivers, enc, keys)
    state.transmissions.add_links(state.round, a, receivers, enc, code, common, tags)
    m = len(receivers)
    if m and all(same[:m]) and NO_KEY_TAG not in tags:
        # every receiver holds the sender's key and got a real tag: nothing to note per
        # receiver, so the witness's verdict comes first; those in time take ``ids``
        if witness_content(state, kind, template, receivers[:1]):
            rows = [c for c in cols[:m] if delays[c] <= timeout]  # channel index = idx
            recv[rows, ia] = ids
        return
    content = None
    idx = state.index_of
    for j, q in enumerate(receivers):
        late = delays[cols[j]] > timeout
        accepted = copy_accepted(
            state, kind, a, q, template, tags[j], heads[j], same[j], rkeys[j], late
        )
        if content is None:  # later copies: the same verdict, and nothing noted again
            content = witness_content(state, kind, template, [q])
        if content and accepted:
            recv[idx[q], ia] = ids
