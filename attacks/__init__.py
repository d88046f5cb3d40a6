"""The fault and attack catalogue (the paper's E1-E14), built on conclave_env's stage hooks.

import attacks
fault = attacks.make("E6", target="cav_1", severity=0.5, start=120.0)
for entry in attacks.catalogue(): print(entry.fault_id, entry.stage, entry.fault_class)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from attacks.catalogue import CATALOGUE, FAULT_CLASSES, FaultEntry
from attacks.perception import PERCEPTION_FAULTS
from attacks.transmit import TRANSMIT_FAULTS
from conclave_env.errors import ConfigError
from conclave_env.stages import Fault

_CLASSES = {**PERCEPTION_FAULTS, **TRANSMIT_FAULTS}


def catalogue() -> list[FaultEntry]:
    """Every fault: id, name, stage, class, severity unit and range, default severity steps."""
    return list(CATALOGUE.values())


def make(
    fault_id: str,
    target: str | Sequence[str] | None = None,
    severity: float | None = None,
    start: float = 0.0,
    **options,
) -> Fault:
    """Build fault ``fault_id`` for ``target`` (one name or several) from simulated time ``start``.

    For E10-E13 the severity may be a count of participants (the paper's N) when no target is
    given: targets are then cav_0..cav_{N-1}. Errors name the bad argument.
    """
    if fault_id not in CATALOGUE:
        raise ConfigError("fault_id", f"unknown fault {fault_id!r} (known: {', '.join(CATALOGUE)})")
    entry = CATALOGUE[fault_id]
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
    if entry.severity_is_count:
        # E12's own severity is the fraction of peers dropped; the paper's N is the target count
        severity_arg = options.pop("drop_fraction", 0.5) if fault_id == "E12" else severity
    else:
        severity_arg = severity
    try:
        return _CLASSES[fault_id](fault_id, targets, severity_arg, start, **options)
    except TypeError as exc:
        raise ConfigError("options", f"{fault_id}: {exc}") from None
    except ValueError as exc:
        raise ConfigError("severity", str(exc)) from None


__all__ = ["CATALOGUE", "FAULT_CLASSES", "FaultEntry", "catalogue", "make"]
