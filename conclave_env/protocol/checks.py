"""Receiver-side checks of one frame, and the evidence they produce.

Blame always goes to the link the frame came in on (links are point-to-point and known, as
Bosco assumes): a stale or foreign message re-sent by p is p's replay, never its author's.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Mapping

from conclave_env.protocol.credentials import GOV, MNF, credential_digest
from conclave_env.protocol.crypto import KeyHolder, Verifier
from conclave_env.protocol.wire import RoundToken, SensingMessage, token_digest

REASONS = (
    "replay",
    "equivocation",
    "invalid-credential",
    "expired-token",
    "malformed",
    "invalid-report",
    "forged-value",
    "false-decision",
    "deviation",
    "unkeyed-frame",
    "missing",
    "revoked",
)
_PRIORITY = {r: i for i, r in enumerate(REASONS)}


def worst(reasons: set[str]) -> str:
    """The reason reported when several apply (most specific first)."""
    return min(reasons, key=_PRIORITY.__getitem__)


class SensingChecker(KeyHolder):
    """Validates sensing messages: freshness, identity binding, token window, signatures."""

    _SHALLOW = ("_chal", "_tok", "_results", "_certified")  # caches of immutable values

    def __init__(self, verifier: Verifier) -> None:
        self.verifier = verifier
        self._chal: dict[bytes, bytes] = {}
        # id(credential) -> (credential, MNF key, GOV key, verdict): the same credential
        # object is shown round after round; kept alive with its entry, so ids stay unique
        self._certified: dict[int, tuple] = {}
        self._tok: dict[tuple[RoundToken, bytes], bytes] = {}
        self._results: dict[tuple, str | None] = {}
        self.stakeholder_pubs: dict[str, bytes] = {}  # public, known to every participant

    def chal_digest(self, chal: bytes) -> bytes:
        d = self._chal.get(chal)
        if d is None:
            if len(self._chal) > 10_000:
                self._chal.clear()
            d = self._chal[chal] = hashlib.sha256(chal).digest()
        return d

    def check(
        self,
        msg: SensingMessage,
        digest: bytes,
        link_sender: str,
        round: int,
        epoch: int,
        round_pubs: Mapping[int, bytes],
    ) -> str | None:
        """None if acceptable, else the reason (blamed on ``link_sender``)."""
        pubs = self.stakeholder_pubs
        key = (
            digest,
            msg.signature,
            link_sender,
            round,
            epoch,
            round_pubs.get(msg.token.epoch),
            pubs.get(MNF),
            pubs.get(GOV),
        )
        hit = self._results.get(key, 0)
        if hit != 0:
            return hit
        if len(self._results) > 30_000:  # bounded: forks share it
            self._results.clear()
        out = self._results[key] = self._check(msg, digest, link_sender, round, epoch, round_pubs)
        return out

    def certified(self, cred) -> bool:
        """Both stakeholders' certificates on the credential verify (each under its own key)."""
        pubs = self.stakeholder_pubs
        if MNF not in pubs or GOV not in pubs:
            return False
        mnf, gov = pubs[MNF], pubs[GOV]
        hit = self._certified.get(id(cred))
        if hit is not None and hit[0] is cred and hit[1] == mnf and hit[2] == gov:
            return hit[3]
        d = credential_digest(cred.uuid, cred.sign_pub, cred.kx_pub, cred.chal)
        ok = self.verifier.verify(mnf, b"cert", d, cred.cert_mnf) and self.verifier.verify(
            gov, b"cert", d, cred.cert_gov
        )
        if len(self._certified) > 10_000:
            self._certified.clear()
        self._certified[id(cred)] = (cred, mnf, gov, ok)
        return ok

    def token_digest(self, tok: RoundToken) -> bytes:
        # keyed by the token and the bits of its float: tokens equal as dataclasses (0.0 and
        # -0.0) but encoded differently must not share a digest
        key = (tok, struct.pack("<d", tok.issued_at))
        d = self._tok.get(key)
        if d is None:
            if len(self._tok) > 10_000:
                self._tok.clear()
            d = self._tok[key] = token_digest(tok)
        return d

    def _check(
        self,
        msg: SensingMessage,
        digest: bytes,
        link_sender: str,
        round: int,
        epoch: int,
        round_pubs: Mapping[int, bytes],
    ) -> str | None:
        rep, tok, cred = msg.report, msg.token, msg.credential
        if msg.sender != link_sender or msg.round != round:
            return "replay"  # someone else's message, or an old one, re-sent
        if rep.sender != msg.sender or rep.round != msg.round:
            return "replay"  # someone else's (or old) report re-wrapped under this identity
        if (
            tok.name != msg.sender
            or tok.uuid != cred.uuid
            or tok.sign_pub != cred.sign_pub
            or tok.kx_pub != cred.kx_pub
            or tok.chal_digest != self.chal_digest(cred.chal)
        ):
            return "invalid-credential"
        if not self.certified(cred):
            return "invalid-credential"  # not enrolled by both stakeholders
        if tok.epoch < epoch - 1:
            return "expired-token"
        pub = round_pubs.get(tok.epoch)
        if tok.epoch > epoch or pub is None:
            return "invalid-credential"
        if not self.verifier.verify(pub, b"token", self.token_digest(tok), tok.signature):
            return "invalid-credential"
        if not self.verifier.verify(cred.sign_pub, b"sensing", digest, msg.signature):
            return "invalid-credential"
        return None


class Evidence:
    """Observations per accused participant; the RSU's own ones decide rejection."""

    def __init__(self) -> None:
        self.notes: dict[str, list[str]] = {}
        self.rsu: dict[str, set[str]] = {}

    def add(self, accused: str, reason: str, observer: str, detail: str) -> None:
        self.notes.setdefault(accused, []).append(f"{reason}: {detail} (seen by {observer})")

    def witness(self, accused: str, reason: str, detail: str, rsu: str) -> None:
        self.rsu.setdefault(accused, set()).add(reason)
        self.add(accused, reason, rsu, detail)

    def verdict(self) -> dict[str, str]:
        return {p: worst(r) for p, r in sorted(self.rsu.items())}
