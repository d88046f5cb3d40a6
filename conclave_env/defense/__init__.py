"""Defenses: the consensus and trust stages. ``make_defense(name)`` builds one by name."""

from __future__ import annotations

from conclave_env.defense.base import (
    Defense,
    FusedTracks,
    ParticipantInfo,
    ParticipantVerdict,
    RoundInput,
    SensorSpec,
    Verdict,
)
from conclave_env.defense.compose import TRUST_STAGES, ComposedDefense, make_trust
from conclave_env.defense.plain import PlainFusion
from conclave_env.errors import ConfigError

DEFENSES = {
    "conclave": lambda: ComposedDefense("conclave", "bosco", "conclave", name="conclave"),
    "trupercept": lambda: ComposedDefense(None, None, "trupercept", name="trupercept"),
    "none": lambda: ComposedDefense(None, None, "none", name="none"),
    "plain": PlainFusion,
}


def make_defense(defense: str | Defense) -> Defense:
    """A Defense from its name ("none", ...) or the object itself."""
    if isinstance(defense, Defense):
        return defense
    if not isinstance(defense, str) or defense not in DEFENSES:
        raise ConfigError(
            "defense",
            f"unknown defense {defense!r} (known: {', '.join(sorted(DEFENSES))}, or a Defense)",
        )
    return DEFENSES[defense]()


__all__ = [
    "TRUST_STAGES", "ComposedDefense", "make_trust", "DEFENSES", "Defense", "FusedTracks", "ParticipantInfo", "ParticipantVerdict", "PlainFusion",
    "RoundInput", "SensorSpec", "Verdict", "make_defense",
]  # fmt: skip
