"""Participant policies: honest, scripted malicious, and learned (trained models).

A policy is a callable ``policy(observation) -> action`` over the env's spaces; every policy
acts through the action interface, so a campaign pits a scripted or a learned attacker against
a defense the same way.
"""

from agents.honest import honest
from agents.learned import LearnedPolicy
from agents.scripted import (
    SCRIPTED,
    InsertionAttacker,
    RemovalAttacker,
    ReplayAttacker,
    SpoofAttacker,
    make_scripted,
)

__all__ = [
    "SCRIPTED",
    "InsertionAttacker",
    "LearnedPolicy",
    "RemovalAttacker",
    "ReplayAttacker",
    "SpoofAttacker",
    "honest",
    "make_scripted",
]
