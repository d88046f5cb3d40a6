"""Learned policy families: one registry the policy search, the benchmark and the CLI read.

A family is a class of attack policies a search draws as flat parameter vectors. It registers
itself with ``@register_family("name")`` (agents/linear.py: ``linear``, agents/adaptive.py:
``adaptive``), and is then searched by ``training.search.search_attacker(family="name")``, run
by default in ``conclave benchmark`` (one search per defense and family) and offered by its
``--families`` option. Another package's family is found through the entry-point group
``conclave_env.policy_families`` (as faults and defenses are, conclave_env/registry.py).

What a family class provides:

- ``from_vector(attackers, vector)``: the policy of a flat parameter vector (all zeros: honest);
- ``PER_ATTACKER``: parameters per attacker (default ``2 * ACTION_SIZE``, the linear family's);
- ``from_json(data)``: its saved form, whose ``"family"`` key is its registered name and whose
  ``"algorithm"`` is ``"CEM"`` (``LinearAttack.load`` hands such a file to its family's class);
- on an instance: ``attackers``, ``policy(attacker) -> (observation -> raw action)`` and
  ``to_json()``.
"""

from __future__ import annotations

import importlib

from conclave_env.errors import ConfigError
from conclave_env.registry import Registry

FAMILY_GROUP = "conclave_env.policy_families"
#: the project's own families, imported (so registered) in this order before any plug-in's
BUILTIN_MODULES = ("agents.linear", "agents.adaptive")


class _FamilyRegistry(Registry[type]):
    """The registry, with the project's own families loaded first on first use."""

    def load_entry_points(self) -> None:
        self._loaded = True
        for module in BUILTIN_MODULES:
            importlib.import_module(module)
        super().load_entry_points()


#: policy families by name (``family_names()``: the project's own first, then the others)
FAMILIES: Registry[type] = _FamilyRegistry("policy family", FAMILY_GROUP, "family")


def register_family(name: str):
    """Class decorator: register a policy family under ``name``."""
    return FAMILIES.decorator(name)


def family_class(family: str | type) -> type:
    """The family class of a registered name, or ``family`` itself if it is a class with a
    ``from_vector``; ConfigError naming ``family`` for anything else."""
    if isinstance(family, str):
        return FAMILIES.lookup(family)
    if isinstance(family, type) and callable(getattr(family, "from_vector", None)):
        return family
    raise ConfigError("family", f"must be a registered family's name, got {family!r}")


def family_names() -> tuple[str, ...]:
    """Every registered family's name: the project's own first (linear, adaptive, whichever
    module was imported first), then the others in registration order."""

    def rank(name: str) -> int:
        module = getattr(FAMILIES[name], "__module__", "")
        return BUILTIN_MODULES.index(module) if module in BUILTIN_MODULES else len(BUILTIN_MODULES)

    return tuple(sorted(FAMILIES, key=rank))


__all__ = ["FAMILIES", "FAMILY_GROUP", "family_class", "family_names", "register_family"]
