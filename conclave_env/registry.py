"""Registries: one place where faults, defenses and trust stages are found by name.

Each registry maps a name to what was registered under it (a fault class, a defense factory, a
trust-stage class). Things register themselves when their module is imported (a decorator or a
class keyword); modules of other installed packages are found through an entry-point group, so
that a worker process that never imported them still knows their names::

    # pyproject.toml of a package that adds a fault or a defense
    [project.entry-points."conclave_env.faults"]
    my_faults = "my_package.my_faults"

The entry points of a registry are loaded the first time it is asked for a name or a listing.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Iterable, Iterator, Mapping
from importlib import metadata
from typing import Generic, TypeVar

from conclave_env.errors import ConfigError

T = TypeVar("T")

#: entry-point groups of the registries (one per kind)
FAULT_GROUP = "conclave_env.faults"
DEFENSE_GROUP = "conclave_env.defenses"
TRUST_GROUP = "conclave_env.trust_stages"
SCENE_GROUP = "conclave_env.scenes"


def _origin(obj: object) -> str:
    return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', repr(obj))}"


class Registry(Mapping[str, T], Generic[T]):
    """Names to registered objects, in registration order; entry points loaded on first use."""

    def __init__(self, kind: str, group: str, field: str) -> None:
        self.kind = kind  # "fault", "defense", ...: used in error messages
        self.group = group  # entry-point group of other packages' modules
        self.field = field  # the argument name an unknown name is reported against
        self._items: dict[str, T] = {}
        self._loaded = False

    def register(self, name: str, obj: T) -> T:
        """Register ``obj`` as ``name``; returns ``obj`` (so it works as a decorator's body).

        Registering the same object again (its module imported twice) replaces it; a different
        object under a taken name is an error.
        """
        if not isinstance(name, str) or not name or name != name.strip():
            raise ConfigError(self.field, f"a {self.kind} name must be a word, got {name!r}")
        old = self._items.get(name)
        if old is not None and old is not obj and _origin(old) != _origin(obj):
            raise ConfigError(
                self.field, f"{self.kind} {name!r} is already registered by {_origin(old)}"
            )
        self._items[name] = obj
        return obj

    def decorator(self, name: str) -> Callable[[T], T]:
        """``@registry.decorator(name)``: register the decorated object as ``name``."""

        def wrap(obj: T) -> T:
            return self.register(name, obj)

        return wrap

    def load_entry_points(self) -> None:
        """Import every module other installed packages list under this registry's group."""
        self._loaded = True
        for ep in metadata.entry_points(group=self.group):
            try:
                ep.load()
            except Exception as exc:  # a broken plug-in must not hide the others
                raise ConfigError(
                    self.field, f"entry point {ep.name!r} ({ep.value}) of {self.group}: {exc}"
                ) from exc

    def _ensure_loaded(self) -> None:
        if not self._loaded:
            self.load_entry_points()

    def lookup(self, name: object) -> T:
        """The object registered as ``name``; ConfigError naming the field and the known names."""
        self._ensure_loaded()
        if not isinstance(name, str) or name not in self._items:
            known = ", ".join(self._items)
            raise ConfigError(self.field, f"unknown {self.kind} {name!r} (known: {known})")
        return self._items[name]

    def __getitem__(self, name: str) -> T:
        self._ensure_loaded()
        return self._items[name]

    def __iter__(self) -> Iterator[str]:
        self._ensure_loaded()
        return iter(list(self._items))

    def __len__(self) -> int:
        self._ensure_loaded()
        return len(self._items)

    def __contains__(self, name: object) -> bool:
        self._ensure_loaded()
        return isinstance(name, str) and name in self._items

    def unregister(self, name: str) -> None:
        """Remove ``name`` (for tests and interactive sessions that redefine a plug-in)."""
        self._items.pop(name, None)

    def __repr__(self) -> str:
        return f"Registry({self.kind}: {', '.join(self._items)})"


def import_modules(package: str, path: Iterable[str]) -> list[str]:
    """Import every module of ``package`` found on ``path`` (its ``__path__``), in name order.

    A package whose modules register things on import (``attacks``, ``conclave_env.defense``)
    calls this at its end, so a new module there is found with no list to edit.
    """
    names = sorted({m.name for m in pkgutil.iter_modules(list(path))})
    for name in names:
        importlib.import_module(f"{package}.{name}")
    return names


__all__ = [
    "DEFENSE_GROUP",
    "FAULT_GROUP",
    "SCENE_GROUP",
    "TRUST_GROUP",
    "Registry",
    "import_modules",
]
