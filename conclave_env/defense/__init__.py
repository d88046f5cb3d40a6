"""Defenses: the consensus and trust stages. ``make_defense(name)`` builds one by name.

The names come from the registry ``DEFENSES`` (``conclave_env.defense.base``): ``conclave``,
``trupercept`` and ``none`` are registered in ``compose.py``, ``plain`` in ``plain.py``. Every
module of this package is imported here, so a new file that registers itself with
``@register_defense("name")`` needs no other edit (docs/extending.md).
"""

from __future__ import annotations

from conclave_env.defense.base import (
    DEFENSES,
    TRUST_STAGES,
    Defense,
    FusedTracks,
    ParticipantInfo,
    ParticipantVerdict,
    RoundInput,
    ScoreDirection,
    SensorSpec,
    Verdict,
    make_defense,
    register_defense,
    register_trust,
    score_direction_of,
)
from conclave_env.defense.compose import ComposedDefense, make_trust
from conclave_env.defense.plain import PlainFusion
from conclave_env.registry import import_modules

import_modules(__name__, __path__)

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
    "ScoreDirection",
    "SensorSpec",
    "Verdict",
    "make_defense",
    "make_trust",
    "register_defense",
    "register_trust",
    "score_direction_of",
]
