"""The fault catalogue, derived from the registrations (``conclave_env.stages.FAULTS``).

Nothing is listed here: a fault class declares its own row (``class X(Fault, fault_id="E15")``
with its name, stage, class, unit, range and steps), and ``CATALOGUE`` is a live view of every
registered fault, ordered by id number.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping

from conclave_env.stages import FAULT_CLASSES, FAULTS, FaultEntry


def _order(fault_id: str) -> tuple[int, str]:
    m = re.fullmatch(r"E(\d+)", fault_id)
    return (int(m.group(1)), "") if m else (10**9, fault_id)


class Catalogue(Mapping[str, FaultEntry]):
    """Fault id -> FaultEntry of every registered fault (E1, E2, ..., E10, ...; then other ids)."""

    def __getitem__(self, fault_id: str) -> FaultEntry:
        return FAULTS[fault_id].entry()

    def __iter__(self) -> Iterator[str]:
        return iter(sorted(FAULTS, key=_order))

    def __len__(self) -> int:
        return len(FAULTS)

    def __contains__(self, fault_id: object) -> bool:
        return fault_id in FAULTS


CATALOGUE: Catalogue = Catalogue()

__all__ = ["CATALOGUE", "FAULT_CLASSES", "Catalogue", "FaultEntry"]
