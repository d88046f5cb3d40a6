"""ConclaveProtocol: authentication + single-shot Bosco consensus, one call per round."""

from __future__ import annotations

import gc
import math

import numpy as np
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey

from conclave_env.errors import ConfigError
from conclave_env.participants import ParticipantInfo
from conclave_env.protocol.agreement import agreement
from conclave_env.protocol.bosco import MIN_ROSTER, T_POLICIES, BoscoConfig, max_t
from conclave_env.protocol.channel import Channel, ChannelConfig
from conclave_env.protocol.checks import SensingChecker
from conclave_env.protocol.credentials import GOV, MNF, Minter, Stakeholder, enroll, issue_epoch
from conclave_env.protocol.crypto import LinkKeys, Verifier, ed_pub, x_pub
from conclave_env.protocol.hooks import TransmitHooks
from conclave_env.protocol.round import ProtocolOutcome, RoundState, outcome
from conclave_env.protocol.rsu import Member, RoadsideUnit
from conclave_env.protocol.sensing import sensing
from conclave_env.protocol.voting import ba_directive, decide, echo, vote
from conclave_env.protocol.wire import (
    MAX_ENTRIES,
    CachedDecoder,
    ProtocolError,
    RoundToken,
    immutable,
)
from conclave_env.protocol.wirelog import WireLog
from conclave_env.report import SensingReport
from conclave_env.stages import Stage
from conclave_env.validation import ReportLimits, ReportValidator

Transcript = list[tuple[int, str, str, bytes]]
REVOCATION_POLICIES = ("epoch", "episode", "none")
_FOREVER = 1 << 62
#: the round's phases, in order: each reads what the earlier ones wrote into the RoundState
PHASES = (sensing, echo, decide, vote, ba_directive, agreement)


class ConclaveProtocol:
    """CONClave's protocol layer: three-party authentication and single-shot consensus.

    ``t`` is the fault bound: an integer, or a policy for the roster's n: "one-step" (the
    default, also ``None``: the largest t with n > 5t, so that from n = 6 on an honest round
    with the whole roster present decides in Bosco's one step, the paper's single-shot
    consensus; t = 1 without the one-step path at n = 4, 5) or "max" (floor((n - 1) / 3), the
    most insiders agreement survives, every round of a roster above 6 then running t + 1
    phase-king phases). A round with fewer present than 5t + 1 has no one-step path either.
    A roster of fewer than 4 is refused unless t=0 is explicit. Tokens live
    ``token_lifetime_s`` seconds per round-signature epoch and are renewed at 0.9 of it.
    """

    EPOCH_BASE = 2  # epochs issued before time 0, so an archive of old tokens exists
    RENEW_AT = 0.9

    def __init__(
        self,
        t: int | str | None = None,
        token_lifetime_s: float = 30.0,
        channel_config: ChannelConfig | None = None,
        limits: ReportLimits | None = None,
        revocation: str = "epoch",
    ) -> None:
        if isinstance(t, str):
            if t not in T_POLICIES:
                raise ConfigError("t", f"must be an integer or one of {T_POLICIES}, got {t!r}")
        elif t is not None and (not isinstance(t, int) or isinstance(t, bool) or t < 0):
            raise ConfigError(
                "t", f"must be a non-negative integer, {' or '.join(T_POLICIES)}, got {t!r}"
            )
        if not (
            isinstance(token_lifetime_s, int | float)
            and math.isfinite(token_lifetime_s)
            and token_lifetime_s > 0
        ):
            raise ConfigError("token_lifetime_s", f"must be > 0, got {token_lifetime_s!r}")
        if channel_config is not None and not isinstance(channel_config, ChannelConfig):
            raise ConfigError("channel_config", "must be a ChannelConfig")
        if limits is not None and not isinstance(limits, ReportLimits):
            raise ConfigError("limits", "must be a ReportLimits")
        self.limits = limits or ReportLimits()
        if revocation not in REVOCATION_POLICIES:
            raise ConfigError(
                "revocation", f"must be one of {REVOCATION_POLICIES}, got {revocation!r}"
            )
        #: what a provable offence costs: "epoch" (rejected and no token renewal for one
        #: epoch's length from the offence, so an offence in an epoch's last round still
        #: costs a whole epoch), "episode" (for the rest of the episode), "none"
        self.revocation = revocation
        self.revoked: dict[str, float] = {}  # name -> the time its revocation ends
        self.t = t
        self.lifetime = float(token_lifetime_s)
        self.channel_config = channel_config or ChannelConfig()
        self._new_caches()
        self.decoder = CachedDecoder()
        #: (key signature, table) of the last round's link table (linkauth.py, link_table)
        self.link_table_cache: tuple | None = None
        self.channel_cache: Channel | None = None  # the last round's (RoundState)
        self._ready = False

    def _new_caches(self) -> None:
        """Empty caches of pure functions (verification, sensing checks, link keys). They are
        keyed by keys, and every episode has new ones: each reset starts them empty, or a
        long-lived environment would keep every past episode's entries (about 60 KB an
        episode). Copies of one episode share theirs (``Defense.fork``)."""
        self.verifier = Verifier()
        self.checker = SensingChecker(self.verifier)
        self.link_keys = LinkKeys()

    # --- episode setup -------------------------------------------------------------------
    def reset(self, participants: tuple[ParticipantInfo, ...], rng: np.random.Generator) -> None:
        """Enroll every participant with both stakeholders, set up the RSU, issue tokens."""
        names = [p.name for p in participants]
        if len(set(names)) != len(names):
            raise ConfigError("participants", "duplicate participant names (Sybil identity)")
        if len(names) > MAX_ENTRIES:
            raise ConfigError(
                "participants",
                f"{len(names)} participants: a roster holds at most {MAX_ENTRIES} (one wire "
                "list entry each)",
            )
        if not isinstance(self.t, int) and len(names) < MIN_ROSTER:
            raise ConfigError(
                "participants",
                f"{len(names)} participants tolerate no Byzantine one (need at least "
                f"{MIN_ROSTER} for t = 1); pass t=0 to run without fault tolerance",
            )
        self.validator = ReportValidator(tuple(participants), self.limits)
        self._new_caches()
        #: the fault bound for the whole episode, fixed by the roster
        self.roster_t = BoscoConfig.make(len(names), self.t).t if names else 0
        self.rng = rng
        self.mnf = Stakeholder(MNF, rng.bytes(32))
        self.gov = Stakeholder(GOV, rng.bytes(32))
        self.stakeholder_pubs = {MNF: self.mnf.public_key, GOV: self.gov.public_key}
        self.checker.stakeholder_pubs = self.stakeholder_pubs  # peers check both certificates
        self.minter = Minter(self.mnf, self.gov)
        self.rsu = RoadsideUnit(self.stakeholder_pubs, rng, self.verifier)
        self.revoked = {}
        self.rsu.revoked = self.revoked  # the RSU refuses renewal while revoked
        self.members: dict[str, Member] = {}
        for name in sorted(names):
            sk = Ed25519PrivateKey.from_private_bytes(rng.bytes(32))
            xk = X25519PrivateKey.from_private_bytes(rng.bytes(32))
            cred = enroll(rng.bytes(16), ed_pub(sk), x_pub(xk), self.mnf, self.gov)
            self.members[name] = Member(name, sk, xk, cred)
        self.peer_tokens: dict[str, dict[str, RoundToken]] = {n: {} for n in self.members}
        self.link_table_cache = None
        #: the last round's wire log (a frozen WireLog; hooks replay from it)
        self.last_transcript: WireLog = WireLog().freeze()
        self.setup_transcript: Transcript = []
        self._issued = -1
        self._ensure_epochs(self.EPOCH_BASE + 1, 0, self.setup_transcript)
        for e in range(self.EPOCH_BASE + 1):  # history: tokens of past epochs
            when = (e - self.EPOCH_BASE) * self.lifetime
            for name in self.members:
                self._renew(name, e, when, 0, (), self.setup_transcript)
        self._ready = True

    def flat_copies(self) -> list[tuple[dict | set, dict | set]]:
        """(container, copy) pairs of this state's dicts and sets whose keys, values and
        items are all immutable (every peer's tokens, each member's archive and attested round
        keys, the RSU's registries, nonces and attestations, the revocation list): a flat copy
        of such a container is its deep copy, without walking every entry. One holding anything
        else (a hostile participant's token of other types) is left out, to be deep-copied as
        usual; so are the caches that key holders share or rebuild themselves.
        ``Defense.fork`` seeds its memo with them."""
        if not self._ready:
            return []
        found: list = list(self.peer_tokens.values())
        for holder in (self, self.rsu, *self.members.values()):
            own = getattr(holder, "_SHALLOW", ()) + getattr(holder, "_FORK_SHARED", ())
            own += getattr(holder, "_KEY_MAPS", ())
            for name, value in vars(holder).items():
                if name in own or type(value) not in (dict, set):
                    continue
                found.append(value)
                if type(value) is dict:  # one level of nesting (the RSU's attestations)
                    found += [v for v in value.values() if type(v) is dict]
        out, seen = [], set()
        for c in found:
            if id(c) in seen:
                continue
            seen.add(id(c))
            if type(c) is set:
                if all(immutable(v) for v in c):
                    out.append((c, set(c)))
            elif all(immutable(k) and immutable(v) for k, v in c.items()):
                out.append((c, dict(c)))
        return out

    def epoch(self, time: float) -> int:
        """The round-signature epoch at simulated ``time``."""
        return self.EPOCH_BASE + math.floor(time / self.lifetime)

    def _ensure_epochs(self, upto: int, round: int, tx: Transcript | WireLog) -> None:
        while self._issued < upto:
            self._issued += 1
            for sender, data in issue_epoch(self.mnf, self.gov, self._issued, self.rsu, self.rng):
                tx.append((round, sender, self.rsu.name, data))

    def _renew(
        self, name: str, epoch: int, time: float, round: int, hooks: tuple, tx: Transcript | WireLog
    ) -> bool:
        m = self.members[name]
        cred = m.credential
        for f in hooks:
            cred = f.tamper_credential(name, cred, self.minter)
        if hooks:
            # an insider's own code made this credential: its request is sealed as the wire
            # would carry it, and one no frame can carry (no credential, a field of the wrong
            # type, length or range, a proof key that is not bytes) is not sent: no renewal
            try:
                data, nonce = m.renewal_request(cred, epoch, time, self.rng)
            except (ProtocolError, TypeError, ValueError, AttributeError, OverflowError):
                return False
        else:
            data, nonce = m.renewal_request(cred, epoch, time, self.rng)
        tx.append((round, name, self.rsu.name, data))
        resp = self.rsu.handle_renewal(data, time, epoch, self.rng)
        if resp is None:
            return False
        tx.append((round, self.rsu.name, name, resp))
        return m.accept_response(resp, nonce, self.stakeholder_pubs, self.verifier)

    # --- one round -----------------------------------------------------------------------
    def run_round(
        self, round: int, time: float, reports: dict[str, SensingReport], faults: tuple = ()
    ) -> ProtocolOutcome:
        """Authenticate and agree on this round's reports (participants absent from
        ``reports`` sit the round out). Transmit-stage faults act through their hooks."""
        if not self._ready:
            raise ConfigError("reset", "call reset() before run_round()")
        for name, rep in reports.items():
            if name not in self.members:
                raise ConfigError("reports", f"unknown participant {name!r}")
            if rep.sender != name or rep.round != round:
                raise ConfigError(
                    "reports",
                    f"report of {name!r} has sender {rep.sender!r}, "
                    f"round {rep.round} (expected {name!r}, {round})",
                )
        tx = WireLog()
        epoch = self.epoch(time)
        self._ensure_epochs(epoch + 1, round, tx)
        hooks = {
            n: tuple(
                f
                for f in faults
                if getattr(f, "stage", None) == Stage.TRANSMIT
                and isinstance(f, TransmitHooks)
                and f.active(n, time)
            )
            for n in reports
        }
        for n in sorted(reports):
            tok = self.members[n].token
            if tok is None or time - tok.issued_at >= self.RENEW_AT * self.lifetime:
                self._renew(n, epoch, time, round, hooks[n], tx)  # the RSU refuses the revoked
        # the RSU's revocation list: revoked participants are left out of the round
        revoked = {n for n in reports if self.revoked.get(n, -math.inf) > time}
        # contents: a report no participant may accept never reaches consensus or fusion
        # (every receiver would refuse it: its sender is rejected with the reason)
        invalid = self.validator.problems(
            {n: r for n, r in reports.items() if n not in revoked} if revoked else reports
        )
        reports = {n: r for n, r in reports.items() if n not in invalid and n not in revoked}
        names = tuple(sorted(reports))
        # fewer present than the roster: the round tolerates what its n allows (n > 3t),
        # and says so (``outcome.t`` < ``outcome.roster_t``), never raises mid-episode
        n = max(1, len(names))
        cfg = BoscoConfig.make(n, min(self.roster_t, max_t(n)))
        self.decoder.clear()  # frames are round-specific: keep no parses alive across rounds
        # The round allocates many short-lived, acyclic objects (freed by reference counting):
        # automatic cyclic collections in the middle of it would only re-traverse what is alive
        # (caches, the transcript). Pause them for the round; the caller's setting is restored.
        paused = gc.isenabled()
        if paused:
            gc.disable()
        try:
            state = RoundState(self, round, time, epoch, names, reports, hooks, cfg, tx)
            for name, why in sorted(invalid.items()):
                state.note(name, "invalid-report", self.rsu.name, why)
            for name in sorted(revoked):
                end = self.revoked[name]
                until = "the episode" if end >= _FOREVER else f"time {end:g}"
                state.note(name, "revoked", self.rsu.name, f"revoked until {until}")
            if state.n:
                for phase in PHASES:
                    phase(state)
            result = outcome(state)
        finally:
            if paused:
                gc.enable()
        if self.revocation != "none":
            until = time + self.lifetime if self.revocation == "epoch" else float(_FOREVER)
            for name, reason in result.rejected.items():
                if reason != "revoked":
                    self.revoked[name] = max(self.revoked.get(name, -1), until)
        self.last_transcript = tx.freeze()  # the result's log, never changed again
        return result
