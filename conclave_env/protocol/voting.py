"""Echo and vote: Bosco's one step over MAC'd links, then the RSU's signed BA directive.

Each participant echoes the digests it accumulated per sender; on the first n - t echoes it
runs Bosco's decide/adopt rule (all receivers at once, vectorized) and sends the result to its
peers and to the RSU, which lists in a signed BaStart the senders not unanimously decided.
"""

from __future__ import annotations

from operator import itemgetter
from typing import TYPE_CHECKING

import numpy as np

from conclave_env.protocol.bosco import bosco_steps
from conclave_env.protocol.crypto import sign
from conclave_env.protocol.wire import BaStart, EchoMessage, VoteMessage, seal

if TYPE_CHECKING:
    from conclave_env.protocol.round import RoundRunner

_ARRIVAL = itemgetter(0, 1)  # (arrival time, sender index): the order echoes are taken in


class VotingPhases:
    """Mixin of RoundRunner: echo, Bosco step, vote and BA directive."""

    def echo_and_vote(self: RoundRunner) -> None:
        names, cc, values = self.names, self.cc, self.values
        acc = self.accepted
        own_m = np.array([[acc[q].get(a, 0) for a in names] for q in names], np.int64)
        own = dict(zip(names, own_m, strict=True))
        t_echo = cc.sensing_timeout_s + cc.echo_timeout_s
        got = self.link_phase(
            EchoMessage,
            lambda a: EchoMessage(self.round, a, "", self.entries_of(own[a], names, values), b""),
            self.echo_send,
            t_echo,
            False,
        )
        vote_send = self.bosco(got, own, t_echo)
        got = self.link_phase(
            VoteMessage,
            lambda a: VoteMessage(
                self.round,
                a,
                "",
                self.entries_of(self.value[a], names, values, self.decided[a].tolist()),
                b"",
            ),
            vote_send,
            t_echo + cc.vote_timeout_s,
            True,
        )
        rsu_votes = {}
        for _, ia, entries in got[self.rsu.name]:
            ids = self.entry_ids(entries, names)
            if ids is None:
                self.note(names[ia], "malformed", self.rsu.name, "vote does not list senders")
                continue
            rsu_votes[ia] = (ids, np.array([e[2] for e in entries], bool))
        self.ba_directive(rsu_votes)

    def bosco(
        self: RoundRunner, got: dict, own: dict[str, np.ndarray], t_echo: float
    ) -> dict[str, float]:
        """Each receiver's Bosco step on its first n - t echoes; returns when it votes."""
        names, n, quorum = self.names, self.n, self.cfg.quorum
        vote_send: dict[str, float] = {}
        rows: list[np.ndarray] = []  # distinct vote rows, and per full receiver its first ones
        row_of: dict[int, int] = {}
        full: list[tuple[str, list[int]]] = []
        entry_ids, echo_send, idx = self.entry_ids, self.echo_send, self.idx
        for q in names:
            votes = [(echo_send[q], idx[q], own[q])]
            for arr, ia, entries in got[q]:
                ids = entry_ids(entries, names)
                if ids is None:
                    self.note(names[ia], "malformed", q, "echo does not list the round's senders")
                    continue
                votes.append((arr, ia, ids))
            votes.sort(key=_ARRIVAL)
            vote_send[q] = votes[-1][0] if len(votes) == n else t_echo
            if len(votes) < quorum:
                self.value[q], self.decided[q] = own[q].copy(), np.zeros(n, bool)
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
                table[np.array([p for _, p in full])], np.stack([own[q] for q, _ in full]), self.cfg
            )
            if not self.cfg.weakly_one_step:
                dec[:] = False  # no one-step path where Bosco's n > 5t does not hold
            for i, (q, _) in enumerate(full):
                self.value[q], self.decided[q] = val[i], dec[i]
        return vote_send

    def ba_directive(self: RoundRunner, rsu_votes: dict) -> None:
        """The RSU lists the senders not unanimously decided; signs and sends the list."""
        names = self.names
        need = np.ones(self.n, bool)
        if len(rsu_votes) == self.n and self.n:
            vals = np.stack([rsu_votes[i][0] for i in range(self.n)])
            decs = np.stack([rsu_votes[i][1] for i in range(self.n)])
            need = ~(decs.all(axis=0) & (vals == vals[0]).all(axis=0))
        senders = tuple(nm for nm, x in zip(names, need.tolist(), strict=True) if x)
        keys = [e for e in self.rsu.round_keys if e <= self.epoch]
        self.ba_set = {q: () for q in names}
        if not keys or not senders:
            return  # no directive by the deadline means: everyone decided in one step
        e = max(keys)
        data, digest = seal(
            BaStart(self.round, e, senders, bytes(64)),
            lambda d: sign(self.rsu.round_keys[e], b"ba-start", d),
        )
        for q in names:
            self.tx.append((self.round, self.rsu.name, q, data))
            msg = self.decode(data)
            pub = self.p.members[q].round_pubs.get(e)
            if (
                isinstance(msg, BaStart)
                and pub is not None
                and msg.round == self.round
                and self.p.verifier.verify(pub, b"ba-start", digest, msg.signature)
            ):
                self.ba_set[q] = msg.senders
        self.ba_senders = senders
