"""The Defense interface: the consensus and trust stages of a round, behind one call.

Also the registries of defenses and trust stages (``DEFENSES``, ``TRUST_STAGES``): a defense
registers a factory under its name with ``@register_defense("name")``, and from then on the
environment (``defense="name"``), campaigns (``conclave eval --defenses``) and training
(``conclave train --defense``) know it. Other packages' defenses are found through the
``conclave_env.defenses`` entry-point group (docs/extending.md).
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from conclave_env.errors import ConfigError
from conclave_env.participants import ParticipantInfo, SensorSpec
from conclave_env.protocol.crypto import SHARE_KEYS
from conclave_env.registry import DEFENSE_GROUP, TRUST_GROUP, Registry
from conclave_env.report import SensingReport

STATUSES = ("trusted", "distrusted", "rejected")
__all__ = [
    "DEFENSES",
    "STATUSES",
    "TRUST_STAGES",
    "Defense",
    "DefenseFactory",
    "FusedTracks",
    "ParticipantInfo",
    "ParticipantVerdict",
    "RoundInput",
    "ScoreDirection",
    "SensorSpec",
    "Verdict",
    "make_defense",
    "register_defense",
    "register_trust",
    "score_direction_of",
]


class ScoreDirection(StrEnum):
    """Which way a defense's per-participant score moves when it trusts a participant less."""

    HIGHER_IS_WORSE = "higher_is_worse"  # CONClave's SDS score rises
    LOWER_IS_WORSE = "lower_is_worse"  # TruPercept's trust falls


@dataclass
class ParticipantVerdict:
    """The defense's word on one participant this round (no ground truth used)."""

    trust: float
    flagged: bool
    status: str = "trusted"
    reason: str | None = None


@dataclass
class FusedTracks:
    """The defense's fused picture of the scene."""

    position: np.ndarray  # (m, 2)
    covariance: np.ndarray  # (m, 2, 2)
    velocity: np.ndarray  # (m, 2)

    @staticmethod
    def empty() -> FusedTracks:
        return FusedTracks(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)))

    def __len__(self) -> int:
        return int(self.position.shape[0])


@dataclass
class RoundInput:
    """What the defense receives for one round."""

    round: int
    time: float
    reports: dict[str, SensingReport]  # the reports as each sender sent them
    faults: tuple = ()  # active faults of the transmit stage (they act inside the protocol)


@dataclass
class Verdict:
    """The outcome of one round's defense."""

    participants: dict[str, ParticipantVerdict]
    fused: FusedTracks
    #: the wire log, (round, sender, receiver, bytes) entries (the protocol's WireLog)
    transcript: Sequence[tuple[int, str, str, bytes]] = field(default_factory=list)
    agreed: dict[str, SensingReport] = field(default_factory=dict)
    #: the protocol's word on the round: "agreed", or "disagreed" when participants not
    #: rejected ended with different views (then only the slots they all hold are agreed)
    agreement: str = "agreed"


class Defense(ABC):
    """Consensus + trust over the round's reports. Subclasses keep their own state per episode.

    What every defense has:

    - ``name``: its name in results and logs;
    - ``score_direction``: which way its scores move with distrust (eval's detection rule reads
      it; the default, ``HIGHER_IS_WORSE``, suits a defense whose scores never move);
    - ``authenticates``: whether it runs its own authenticated wire. If not (the default), the
      base class's ``run_round`` first passes the round through ``unauthenticated_wire``, where
      the transmit faults (E10-E13) act at face value, so no defense is immune to them by
      omission. If it does, the round's transmit faults reach its own protocol in ``judge``;
    - ``reset`` and ``judge``: the two methods a subclass writes (``run_round`` is the base's).

    ``Defense(auth=..., consensus=..., trust=...)`` composes one from parts (see
    ``conclave_env.defense.compose.ComposedDefense``), e.g. CONClave's protocol with
    TruPercept's trust: ``Defense(auth="conclave", consensus="bosco", trust="trupercept")``.
    """

    name: str = "defense"
    score_direction: ScoreDirection = ScoreDirection.HIGHER_IS_WORSE
    authenticates: bool = False
    #: the wire's memory: what each participant sent in the last round seen (for replays)
    _wire_round: int = -2
    _wire_sent: dict[str, SensingReport] = {}  # replaced each round, never mutated

    #: the digest of the episode's history of agreed reports, where the defense keeps one
    #: (``share_trust``; conclave_env/defense/history.py), else None
    history: bytes | None = None

    #: what ``Defense(...)`` builds (ComposedDefense, set by conclave_env.defense.compose)
    _composer: Callable[..., Defense] | None = None

    def __new__(cls, *args, **kwargs):
        if cls is Defense:
            if Defense._composer is None:  # pragma: no cover - compose is imported with the package
                raise ConfigError("defense", "conclave_env.defense.compose is not loaded")
            return Defense._composer(*args, **kwargs)
        return super().__new__(cls)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "run_round" in cls.__dict__:
            raise TypeError(
                f"{cls.__qualname__}: override judge(), not run_round(): run_round is the base "
                "class's, so that transmit faults reach every defense"
            )

    @property
    def higher_is_worse(self) -> bool:
        """Whether a rising score means less trust (``score_direction``, as a bool)."""
        return self.score_direction != ScoreDirection.LOWER_IS_WORSE

    @abstractmethod
    def reset(self, participants: tuple[ParticipantInfo, ...], rng: np.random.Generator) -> None:
        """Start a new episode with these participants; all randomness comes from ``rng``."""

    @abstractmethod
    def judge(self, round_input: RoundInput) -> Verdict:
        """Agree on and score one round's reports, as they arrived.

        Without ``authenticates``, ``round_input.reports`` is what the unauthenticated wire
        delivered and ``round_input.faults`` is empty; with it, they are the reports as sent and
        the round's transmit faults, for the defense's own protocol to carry.
        """

    def use_kernels(self, choice: str) -> None:
        """Run the numeric stages with ``choice`` ("compiled", "reference" or "auto":
        conclave_env/kernels) from the next ``reset``; defenses without any ignore it."""
        return None

    def share_trust(self, memo: Any) -> None:
        """Share trust outcomes with copies of this episode through ``memo`` (a
        ``conclave_env.defense.history.TrustMemo``), where the defense can; call before
        ``reset``. Nothing by default."""
        return None

    def fork(self) -> Defense:
        """An independent copy of the episode state, for a counterfactual round.

        It gives the verdicts ``copy.deepcopy(self)`` would give; it is cheaper because the
        parts no round mutates (``_fork_shared``: registries, configuration, records replaced
        rather than mutated, and the protocol's key objects) are shared with the original
        instead of copied.
        """
        return copy.deepcopy(self, self.fork_memo())

    def fork_memo(self) -> dict[int, Any]:
        """A ``copy.deepcopy`` memo that shares what ``fork`` shares.

        Deep-copying something that holds this defense (an environment) with it forks the
        defense inside the copy: ``fork``'s verdicts at ``fork``'s cost. A fresh memo per copy.
        """
        shared = self._fork_shared()
        memo: dict[int, Any] = {id(o): o for o in shared}
        memo[id(memo)] = keep = list(shared)  # deepcopy's keep-alive list
        for original, copied in self._fork_copies():  # copied already, more cheaply
            if id(original) not in memo:  # what is shared stays shared
                memo[id(original)] = copied
                keep.append(original)
        memo[SHARE_KEYS] = True  # immutable key objects are shared, not rebuilt
        return memo

    def _fork_shared(self) -> tuple:
        """Objects ``fork`` shares: ones no ``run_round`` mutates (here the wire's memory, which
        is replaced each round, never mutated). Subclasses add theirs."""
        return (self._wire_sent,)

    def _fork_copies(self) -> list[tuple[Any, Any]]:
        """(original, copy) pairs ``fork`` takes as the deep copies of those originals: mutable
        containers of immutable values, copied flat (none here). Subclasses add theirs."""
        return []

    def run_round(self, round_input: RoundInput) -> Verdict:
        """One round: the wire (where transmit faults act), then ``judge``."""
        if self.authenticates:
            self._remember_sent(round_input)
            return self.judge(round_input)
        return self.judge(self.unauthenticated_wire(round_input))

    def unauthenticated_wire(self, round_input: RoundInput) -> RoundInput:
        """What arrives when nothing is authenticated: transmit faults act at face value.

        Each active transmit fault rewrites or removes its targets' reports
        (``Fault.tamper_unauthenticated``: a replay is taken as the target's own, a dropped
        packet is missing); nothing checks credentials or agreement.
        """
        previous = self._remember_sent(round_input)
        delivered = dict(round_input.reports)
        for fault in round_input.faults:
            for name in fault.target:
                if name in round_input.reports:
                    out = fault.tamper_unauthenticated(
                        round_input.reports[name], previous, round_input.round
                    )
                    if out is None:
                        delivered.pop(name, None)
                    else:
                        delivered[name] = out
        return RoundInput(round_input.round, round_input.time, delivered, ())

    def _remember_sent(self, round_input: RoundInput) -> dict[str, SensingReport]:
        """Record this round's reports as sent; returns the previous round's (empty if none)."""
        consecutive = self._wire_round == round_input.round - 1
        previous = self._wire_sent if consecutive else {}
        self._wire_round, self._wire_sent = round_input.round, dict(round_input.reports)
        return previous


#: a defense factory: the scenario's ScenarioConfig (or None for the defaults) -> a Defense
DefenseFactory = Callable[..., Defense]

#: defenses by name: each entry is a factory ``f(config=None) -> Defense``
DEFENSES: Registry[DefenseFactory] = Registry("defense", DEFENSE_GROUP, "defense")
#: trust stages by name (``ComposedDefense(trust=name)``): each entry is a class or factory
#: called with no arguments
TRUST_STAGES: Registry[Callable[[], Any]] = Registry("trust stage", TRUST_GROUP, "trust")


def register_defense(name: str) -> Callable[[DefenseFactory], DefenseFactory]:
    """Decorator: register a defense factory (or a Defense class taking ``config=None``)."""
    return DEFENSES.decorator(name)


def register_trust(name: str) -> Callable[[Callable[[], Any]], Callable[[], Any]]:
    """Decorator: register a trust stage class (or zero-argument factory) for ComposedDefense."""
    return TRUST_STAGES.decorator(name)


def score_direction_of(name: str) -> ScoreDirection | None:
    """The score direction of registered defense ``name`` (built with the default scenario), or
    None if no defense of that name is registered: for readers of results that hold names only."""
    if name not in DEFENSES:
        return None
    return make_defense(name).score_direction


def make_defense(defense: str | Defense, config: Any = None) -> Defense:
    """A Defense from its registered name or the object itself; ConfigError for anything else."""
    if isinstance(defense, Defense):
        out = defense
    else:
        factory = DEFENSES.lookup(defense)
        out = factory(config)
        if not isinstance(out, Defense):
            raise ConfigError(
                "defense", f"the factory of {defense!r} returned {type(out).__name__}"
            )
    if config is not None:  # the scenario's choice of numeric kernels
        out.use_kernels(getattr(config, "kernels", "auto"))
    return out
