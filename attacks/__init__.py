"""The fault and attack catalogue (the paper's E1-E14), built on conclave_env's stage hooks.

import attacks
fault = attacks.make("E6", target="cav_1", severity=0.5, start=120.0)
for entry in attacks.catalogue(): print(entry.fault_id, entry.stage, entry.fault_class)

Every module of this package is imported here, so a fault class in a new file of ``attacks/``
(``class X(Fault, fault_id="E15")``) is registered with no other edit; faults of other packages
register through the ``conclave_env.faults`` entry-point group (see docs/extending.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from attacks.catalogue import CATALOGUE, FAULT_CLASSES, FaultEntry
from conclave_env.errors import ConfigError
from conclave_env.registry import import_modules
from conclave_env.stages import FAULTS, Fault

import_modules(__name__, __path__)


def catalogue() -> list[FaultEntry]:
    """Every registered fault: id, name, stage, class, unit and range, default severity steps."""
    return list(CATALOGUE.values())


def make(
    fault_id: str,
    target: str | Sequence[str] | None = None,
    severity: float | None = None,
    start: float = 0.0,
    **options,
) -> Fault:
    """Build fault ``fault_id`` for ``target`` (one name or several) from simulated time ``start``.

    ``options`` are the fault's own fields (E5's ``per``, E14's ``n`` and ``offset_m``, ...);
    N is read by the fault's catalogue row under them (``Fault.reading``). For faults whose
    severity is a count of participants (E10-E14, the paper's N), targets are cav_0..cav_{N-1}
    when none are given. Errors name the bad argument.
    """
    if not isinstance(fault_id, str) or fault_id not in CATALOGUE:
        raise ConfigError("fault_id", f"unknown fault {fault_id!r} (known: {', '.join(CATALOGUE)})")
    cls = FAULTS[fault_id]
    entry = cls.reading(options)
    if severity is None:
        severity = entry.steps[0]
    try:
        severity = float(severity)
    except (TypeError, ValueError):
        raise ConfigError("severity", f"must be a number, got {severity!r}") from None
    lo, hi = entry.severity_range
    if not math.isfinite(severity) or not lo <= severity <= hi:
        raise ConfigError(
            "severity", f"{fault_id} takes {lo:g}..{hi:g} {entry.unit}, got {severity!r}"
        )
    if target is None:
        if not entry.severity_is_count:
            raise ConfigError("target", f"{fault_id} needs a target participant")
        target = tuple(f"cav_{i}" for i in range(int(severity)))
    targets = (target,) if isinstance(target, str) else tuple(target)
    if not targets or not all(isinstance(t, str) and t for t in targets):
        raise ConfigError("target", f"must be a participant name or a list of them, got {target!r}")
    try:
        start = float(start)
    except (TypeError, ValueError):
        raise ConfigError("start", f"must be a number of seconds, got {start!r}") from None
    if not math.isfinite(start) or start < 0:
        raise ConfigError("start", f"must be a non-negative number of seconds, got {start!r}")
    try:
        severity_arg = cls.severity_argument(severity, options)
        return cls(fault_id, targets, severity_arg, start, **options)
    except ConfigError:
        raise
    except TypeError as exc:
        raise ConfigError("options", f"{fault_id}: {exc}") from None
    except ValueError as exc:
        raise ConfigError("severity", str(exc)) from None


__all__ = ["CATALOGUE", "FAULTS", "FAULT_CLASSES", "FaultEntry", "catalogue", "make"]
