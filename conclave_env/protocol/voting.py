"""Bosco's one step over MAC'd links, then the RSU's signed BA directive: four phases.

``echo``: each participant echoes the digests it accumulated per sender. ``decide``: on its
first n - t echoes each runs Bosco's decide/adopt rule (all receivers at once, vectorized).
``vote``: each sends the result to its peers and to the RSU. ``ba_directive``: the RSU lists in
a signed BaStart the senders not unanimously decided, for the agreement phase.
"""

from __future__ import annotations

from operator import itemgetter

import numpy as np

from conclave_env.protocol.bosco import bosco_steps
from conclave_env.protocol.crypto import sign
from conclave_env.protocol.linkauth import link_phase
from conclave_env.protocol.round import RoundState
from conclave_env.protocol.wire import BaStart, EchoMessage, VoteMessage, seal

_ARRIVAL = itemgetter(0, 1)  # (arrival time, sender index): the order echoes are taken in


def _echo_deadline(state: RoundState) -> float:
    cc = state.channel_config
    return cc.sensing_timeout_s + cc.echo_timeout_s


def echo(state: RoundState) -> None:
    """Each participant sends its accumulated set to every peer (not to the RSU).

    Reads ``accepted`` and ``echo_time``. Writes ``own_values`` (each one's accepted set as
    value ids per slot), ``echoes`` (what each receiver accepted in time), ``echo_on_air``
    (through the witness), the wire log and the evidence."""
    names, acc = state.participants, state.accepted
    own_m = np.array([[acc[q].get(a, 0) for a in names] for q in names], np.int64)
    own = state.own_values = dict(zip(names, own_m, strict=True))
    rnd, entries_of = state.round, state.entries_of
    state.echoes = link_phase(
        state,
        EchoMessage,
        lambda a: EchoMessage(rnd, a, "", entries_of(own[a]), b""),
        state.echo_time,
        _echo_deadline(state),
        False,
    )


def decide(state: RoundState) -> None:
    """Each receiver's Bosco step on its first n - t echoes (its own set counts as one).

    Reads ``echoes``, ``own_values`` and ``echo_time``. Writes ``bosco_value`` and
    ``bosco_decided`` per participant and slot, ``vote_time`` (when each one votes: on its
    last echo, or at the echo deadline if some never came) and the evidence."""
    names, n, quorum, cfg = state.participants, state.n, state.bosco.quorum, state.bosco
    own, got, t_echo = state.own_values, state.echoes, _echo_deadline(state)
    value, decided, vote_time = state.bosco_value, state.bosco_decided, state.vote_time
    rows: list[np.ndarray] = []  # distinct vote rows, and per full receiver its first ones
    row_of: dict[int, int] = {}
    full: list[tuple[str, list[int]]] = []
    entry_ids, echo_time, index_of = state.entry_ids, state.echo_time, state.index_of
    for q in names:
        votes = [(echo_time[q], index_of[q], own[q])]
        for arr, ia, entries in got[q]:
            ids = entry_ids(entries, names)
            if ids is None:
                state.note(names[ia], "malformed", q, "echo does not list the round's senders")
                continue
            votes.append((arr, ia, ids))
        votes.sort(key=_ARRIVAL)
        vote_time[q] = votes[-1][0] if len(votes) == n else t_echo
        if len(votes) < quorum:
            value[q], decided[q] = own[q].copy(), np.zeros(n, bool)
            continue
        picks = []
        for v in votes[:quorum]:
            r = row_of.get(id(v[2]))
            if r is None:
                r = row_of[id(v[2])] = len(rows)
                rows.append(v[2])
            picks.append(r)
        full.append((q, picks))
    if full:
        table = np.stack(rows)
        val, dec = bosco_steps(
            table[np.array([p for _, p in full])], np.stack([own[q] for q, _ in full]), cfg
        )
        if not cfg.weakly_one_step:
            dec[:] = False  # no one-step path where Bosco's n > 5t does not hold
        for i, (q, _) in enumerate(full):
            value[q], decided[q] = val[i], dec[i]


def vote(state: RoundState) -> None:
    """Each participant sends its Bosco value and decided flag per slot to its peers and to
    the RSU.

    Reads ``bosco_value``, ``bosco_decided`` and ``vote_time``. Writes ``rsu_votes`` (the
    votes the RSU accepted, by sender index), the wire log and the evidence."""
    names, rnd, rsu = state.participants, state.round, state.rsu.name
    value, decided, entries_of = state.bosco_value, state.bosco_decided, state.entries_of
    got = link_phase(
        state,
        VoteMessage,
        lambda a: VoteMessage(rnd, a, "", entries_of(value[a], decided[a].tolist()), b""),
        state.vote_time,
        _echo_deadline(state) + state.channel_config.vote_timeout_s,
        True,
    )
    rsu_votes = state.rsu_votes
    for _, ia, entries in got[rsu]:
        ids = state.entry_ids(entries, names)
        if ids is None:
            state.note(names[ia], "malformed", rsu, "vote does not list senders")
            continue
        rsu_votes[ia] = (ids, np.array([e[2] for e in entries], bool))


def ba_directive(state: RoundState) -> None:
    """The RSU lists the senders not unanimously decided; signs and sends the list.

    Reads ``rsu_votes``. Writes ``ba_senders`` (the list) and ``ba_slots`` (per participant
    the list it verified: the slots it runs agreement for), and the wire log."""
    names, n, rsu, rsu_votes = state.participants, state.n, state.rsu, state.rsu_votes
    need = np.ones(n, bool)
    if len(rsu_votes) == n and n:
        vals = np.stack([rsu_votes[i][0] for i in range(n)])
        decs = np.stack([rsu_votes[i][1] for i in range(n)])
        need = ~(decs.all(axis=0) & (vals == vals[0]).all(axis=0))
    senders = tuple(nm for nm, x in zip(names, need.tolist(), strict=True) if x)
    keys = [e for e in rsu.round_keys if e <= state.epoch]
    state.ba_slots = {q: () for q in names}
    if not keys or not senders:
        return  # no directive by the deadline means: everyone decided in one step
    e = max(keys)
    data, digest = seal(
        BaStart(state.round, e, senders, bytes(64)),
        lambda d: sign(rsu.round_keys[e], b"ba-start", d),
    )
    members, verifier = state.protocol.members, state.protocol.verifier
    for q in names:
        state.transmissions.append((state.round, rsu.name, q, data))
        msg = state.decode(data)
        pub = members[q].round_pubs.get(e)
        if (
            isinstance(msg, BaStart)
            and pub is not None
            and msg.round == state.round
            and verifier.verify(pub, b"ba-start", digest, msg.signature)
        ):
            state.ba_slots[q] = msg.senders
    state.ba_senders = senders
