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
from conclave_env.defense.trust_conclave import ConclaveTrust
from conclave_env.errors import ConfigError


def _conclave(config=None) -> Defense:
    """CONClave: authentication + Bosco + CONClave trust, matched to the scenario's models."""
    trust = ConclaveTrust()
    if config is not None:
        trust = ConclaveTrust(
            localization={"cav": config.cav_localization, "cis": config.cis_localization},
            round_s=config.round_s,
            min_visibility=config.min_visibility,
        )
    return ComposedDefense("conclave", "bosco", trust, name="conclave")


#: Defenses by name; each factory takes the ScenarioConfig (or None for the defaults).
DEFENSES = {
    "conclave": _conclave,
    "trupercept": lambda config=None: ComposedDefense(None, None, "trupercept", name="trupercept"),
    "none": lambda config=None: ComposedDefense(None, None, "none", name="none"),
    "plain": lambda config=None: PlainFusion(),
}


def make_defense(defense: str | Defense, config=None) -> Defense:
    """A Defense from its name ("conclave", "trupercept", "none", "plain") or the object itself."""
    if isinstance(defense, Defense):
        return defense
    if not isinstance(defense, str) or defense not in DEFENSES:
        raise ConfigError(
            "defense",
            f"unknown defense {defense!r} (known: {', '.join(sorted(DEFENSES))}, or a Defense)",
        )
    return DEFENSES[defense](config)


__all__ = [
    "DEFENSES",
    "TRUST_STAGES",
    "ComposedDefense",
    "Defense",
    "FusedTracks",
    "ParticipantInfo",
    "ParticipantVerdict",
    "PlainFusion",
    "RoundInput",
    "SensorSpec",
    "Verdict",
    "make_defense",
    "make_trust",
]
