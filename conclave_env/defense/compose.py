"""Defenses as compositions of authentication, consensus and trust.

``ComposedDefense(auth=..., consensus=..., trust=...)``:
- ``auth="conclave", consensus="bosco"``: CONClave's protocol (three-party authentication and
  single-shot Bosco consensus run as one protocol, so they come together); its rejections become
  ``status="rejected"`` with the protocol's reason, and only the agreed reports reach trust.
- ``auth=None, consensus=None``: the wire is trusted as it is. Transmit faults still act on what
  crosses it, through ``Fault.tamper_unauthenticated`` (a replay is taken at face value, a
  dropped packet is missing), but nothing checks credentials or agreement.
- ``trust``: "conclave" (CONClave's SDS scoring), "trupercept" (the baseline) or "none" (the
  same JPDA/UKF fusion of every report, no scores), or any TrustStage object.

So an ablation (CONClave's protocol with TruPercept's trust) is one line:
``ComposedDefense(auth="conclave", consensus="bosco", trust="trupercept")``.

This module also registers the built-in trust stages and the composed defenses ``conclave``,
``trupercept`` and ``none`` (``conclave_env.defense.base.DEFENSES``).
"""

from __future__ import annotations

import numpy as np

from conclave_env.defense.base import (
    TRUST_STAGES,
    Defense,
    ParticipantInfo,
    ParticipantVerdict,
    RoundInput,
    ScoreDirection,
    Verdict,
    register_defense,
)
from conclave_env.defense.history import ROOT, TrustMemo, extend, freeze
from conclave_env.defense.trust_base import NoTrust, TrustOutcome, TrustStage
from conclave_env.defense.trust_conclave import ConclaveTrust
from conclave_env.defense.trust_trupercept import TruPerceptTrust
from conclave_env.errors import ConfigError
from conclave_env.protocol import ConclaveProtocol
from conclave_env.validation import ReportValidator

TRUST_STAGES.register("conclave", ConclaveTrust)
TRUST_STAGES.register("trupercept", TruPerceptTrust)
TRUST_STAGES.register("none", NoTrust)


def make_trust(trust: str | TrustStage) -> TrustStage:
    """A trust stage from its registered name or the object itself."""
    if isinstance(trust, TrustStage):
        return trust
    out = TRUST_STAGES.lookup(trust)()
    if not isinstance(out, TrustStage):
        raise ConfigError("trust", f"the factory of {trust!r} returned {type(out).__name__}")
    return out


class ComposedDefense(Defense):
    """Authentication + consensus (optional, together) followed by a trust stage."""

    def __init__(
        self,
        auth: str | None = None,
        consensus: str | None = None,
        trust: str | TrustStage = "none",
        name: str | None = None,
        protocol: ConclaveProtocol | None = None,
    ) -> None:
        if auth not in (None, "conclave"):
            raise ConfigError("auth", f"must be None or 'conclave', got {auth!r}")
        if consensus not in (None, "bosco"):
            raise ConfigError("consensus", f"must be None or 'bosco', got {consensus!r}")
        if (auth is None) != (consensus is None):
            raise ConfigError(
                "consensus",
                "CONClave's authentication and Bosco consensus run as one protocol: "
                "set both (auth='conclave', consensus='bosco') or neither",
            )
        self.protocol = protocol or (ConclaveProtocol() if auth else None)
        self.trust = make_trust(trust)
        #: CONClave's protocol carries the transmit faults itself; without it, the base's wire
        self.authenticates = self.protocol is not None
        #: a rising score means less trust (CONClave's SDS), a falling one (TruPercept's)
        self.score_direction = (
            ScoreDirection.HIGHER_IS_WORSE
            if getattr(self.trust, "higher_is_worse", True)
            else ScoreDirection.LOWER_IS_WORSE
        )
        self.name = name or "+".join(
            [x for x in (auth, consensus) if x] + [getattr(self.trust, "name", "trust")]
        )
        self._memo: TrustMemo | None = None
        self._behind: list[tuple[int, float, dict]] = []  # rounds read from the memo since

    def reset(self, participants: tuple[ParticipantInfo, ...], rng: np.random.Generator) -> None:
        self.participants = participants
        protocol_rng, trust_rng = rng.spawn(2)
        if self.protocol is not None:
            self.protocol.reset(participants, protocol_rng)
        self.trust.reset(participants, trust_rng)
        self.validator = ReportValidator(participants)
        self.history = ROOT if self._memo is not None else None
        self._behind = []

    def use_kernels(self, choice: str) -> None:
        """The trust stage's fusion runs ``choice``'s kernels (conclave_env/kernels)."""
        if hasattr(self.trust, "kernels"):
            self.trust.kernels = choice

    def share_trust(self, memo: TrustMemo | None) -> None:
        """Read trust outcomes from ``memo`` where this episode's history of agreed reports
        equals one a copy already scored (docs: conclave_env/defense/history.py); before
        ``reset``, and one memo per episode. ``history`` then holds the digest."""
        self._memo = memo

    def _score(self, round: int, time: float, agreed: dict) -> TrustOutcome:
        if self._memo is None:
            return self.trust.score(round, time, agreed)
        self.history = extend(self.history, round, time, agreed)
        key = (self.name, self.history)
        hit = self._memo.outcomes.get(key)
        if hit is not None:
            self._behind.append((round, time, agreed))
            return hit
        for r, t, a in self._behind:  # catch up: the rounds read from the memo, in order
            self.trust.score(r, t, a)
        self._behind = []
        out = self.trust.score(round, time, agreed)
        f = out.fused
        freeze(f.position, f.covariance, f.velocity, out.track_ids, out.contributors)
        self._memo.outcomes[key] = out
        return out

    def _fork_copies(self) -> list:
        """The protocol's containers of immutable tokens and keys (``flat_copies``)."""
        p = self.protocol
        if isinstance(p, ConclaveProtocol):
            return p.flat_copies()
        return []

    def _fork_shared(self) -> tuple:
        """The registry, the validator, the trust stage's constant parts and the protocol's
        records that rounds replace but never mutate (its transcripts, limits, configuration),
        and its frame decoder (docs: a cache of a pure function, which receivers may share)."""
        if not hasattr(self, "validator"):  # not reset yet: nothing worth sharing
            return super()._fork_shared()
        shared = super()._fork_shared() + (self.participants, self.validator)
        shared += self.trust.fork_shared()
        p = self.protocol
        if isinstance(p, ConclaveProtocol):
            shared += (p.limits, p.channel_config, p.validator, p.setup_transcript)
            # the decoder: a cache of a pure function of the bytes, cleared at each round
            shared += (p.last_transcript, p.decoder)
            # the last round's link table: a pure function of its signature, read, never
            # mutated (linkauth.py ``link_table``); a round replaces it
            if p.link_table_cache is not None:
                shared += (p.link_table_cache,)
        return shared

    def judge(self, round_input: RoundInput) -> Verdict:
        """The protocol's agreement and rejections (if any), then the trust stage's scores."""
        rejected: dict[str, str] = {}
        transcript: list = []
        agreement = "agreed"
        if self.protocol is not None:
            outcome = self.protocol.run_round(
                round_input.round, round_input.time, round_input.reports, round_input.faults
            )
            agreed = {n: r for n, r in outcome.agreed.items() if n not in outcome.rejected}
            rejected = dict(outcome.rejected)
            transcript = outcome.transcript
            agreement = outcome.status
        else:
            agreed = dict(round_input.reports)
            # hostile contents never reach fusion: the same checks as the protocol's
            for name in self.validator.problems(agreed):
                rejected[name] = "invalid-report"
                del agreed[name]
        result = self._score(round_input.round, round_input.time, agreed)
        verdicts = {}
        for p in self.participants:
            trust = float(result.trust.get(p.name, float("nan")))
            if p.name in rejected:
                verdicts[p.name] = ParticipantVerdict(trust, True, "rejected", rejected[p.name])
                continue
            reason = result.reasons.get(p.name)
            flagged = bool(result.flagged.get(p.name, False))
            if flagged or reason is not None:
                why = reason or "trust"
                verdicts[p.name] = ParticipantVerdict(trust, flagged, "distrusted", why)
            else:
                verdicts[p.name] = ParticipantVerdict(trust, False)
        # the protocol's frozen WireLog as it is (a list copy would hold every frame whole)
        return Verdict(verdicts, result.fused, transcript, agreed, agreement)


Defense._composer = ComposedDefense


@register_defense("conclave")
def conclave(config=None, name: str = "conclave", t: int | str | None = None, **options) -> Defense:
    """CONClave: authentication + Bosco + CONClave trust, matched to the scenario's models;
    ``t`` is the protocol's fault bound (ConclaveProtocol: default "one-step", or "max", or an
    integer); ``options`` go to ConclaveTrust (the variants in variants.py)."""
    if config is not None:
        options = {
            "localization": {"cav": config.cav_localization, "cis": config.cis_localization},
            "round_s": config.round_s,
            "min_visibility": config.min_visibility,
            **options,
        }
    protocol = None if t is None else ConclaveProtocol(t=t)
    return ComposedDefense(
        "conclave", "bosco", ConclaveTrust(**options), name=name, protocol=protocol
    )


@register_defense("trupercept")
def trupercept(config=None) -> Defense:
    """TruPercept's trust on an unauthenticated wire."""
    return ComposedDefense(None, None, "trupercept", name="trupercept")


@register_defense("none")
def no_trust(config=None) -> Defense:
    """The same JPDA/UKF fusion of every report, no trust scoring, on an unauthenticated wire."""
    return ComposedDefense(None, None, "none", name="none")
