"""Phase-king agreement for the senders in the RSU's directive, over the same MAC'd channel."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from conclave_env.protocol.crypto import NO_KEY_TAG
from conclave_env.protocol.linkauth import Sent
from conclave_env.protocol.messages import BaMessage
from conclave_env.protocol.phase_king import NO_VALUE, king_of, phase_king

if TYPE_CHECKING:
    from conclave_env.protocol.round import RoundRunner


class AgreementPhase:
    """Mixin of RoundRunner: the underlying Byzantine agreement Bosco falls back on."""

    def agreement(self: RoundRunner) -> None:
        names, n = self.names, self.n
        self.view = {q: self.value[q].copy() for q in names}
        s_names = self.ba_senders
        if not s_names:
            return
        cols = [self.idx[s] for s in s_names]
        inputs = np.stack([self.value[q][cols] for q in names])
        pos = {s: j for j, s in enumerate(s_names)}
        lookup = self.p.decoder.lookup

        def exchange(phase: int, step: int, out: np.ndarray) -> np.ndarray:
            delays = self.channel.draw(self.p.rng).tolist()
            recv = np.full((n, n, len(cols)), NO_VALUE, np.int64)
            sent = Sent()
            speakers = [king_of(phase, n)] if step == 3 else range(n)
            for ia in speakers:
                a = names[ia]
                recv[ia, ia] = out[ia]
                entries = tuple(
                    (s, self.values[v])
                    for s, v in zip(s_names, out[ia].tolist(), strict=True)
                    if v >= 0
                )
                others = [q for q in names if q != a]
                frames = self.link_frames(
                    BaMessage(self.round, a, "", phase, step, entries, b""), others
                )
                for q, pkt in self.send_all(a, others, frames, sent):
                    ok = delays[ia][self.idx[q]] <= self.cc.ba_step_timeout_s
                    msg = self.link_frame(pkt, BaMessage, a, q, ok)
                    seen = lookup(pkt)
                    if not (
                        type(seen) is BaMessage
                        and seen.sender == a
                        and seen.round == self.round
                        and seen.receiver == q
                        and seen.phase == phase
                        and seen.step == step
                    ):
                        continue
                    if seen.tag == NO_KEY_TAG:
                        self.witness_unkeyed(BaMessage, seen, q)
                    if not self.witness_content(BaMessage, seen, [q]) or msg is None:
                        continue
                    row = recv[self.idx[q], ia]
                    for s, v in msg.entries:
                        j = pos.get(s)
                        if j is not None:
                            row[j] = self.intern(v)
            self.witness_missing(sent, [names[i] for i in speakers], names, f"BA step {step}")
            return recv

        final = phase_king(self.cfg, inputs, exchange)
        for iq, q in enumerate(names):
            if self.ba_set[q]:
                self.view[q][cols] = final[iq]
