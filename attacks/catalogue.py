"""The fault and attack catalogue: every fault id with its stage, class and severity scale."""

from __future__ import annotations

from dataclasses import dataclass

from attacks.perception import PERCEPTION_FAULTS
from attacks.transmit import TRANSMIT_FAULTS
from conclave_env.stages import Stage

FAULT_CLASSES = ("sensor_extrinsics", "injection_removal", "software", "communication")


@dataclass(frozen=True)
class FaultEntry:
    """One catalogue row."""

    fault_id: str
    name: str
    stage: str
    fault_class: str
    unit: str
    severity_range: tuple[float, float]
    #: the paper protocol's severity steps (10 per fault for E1-E9, 4 for E10-E14)
    steps: tuple[float, ...]
    #: communication faults of the paper vary how many participants are affected: the
    #: severity of E10-E13 is that number (targets cav_0..cav_{N-1} by default)
    severity_is_count: bool = False


def _steps(lo: float, hi: float, n: int) -> tuple[float, ...]:
    return tuple(round(lo + (hi - lo) * i / (n - 1), 6) for i in range(n))


_TRANSMIT_META = {
    "E10": ("unauthorized user (invalid authentication challenge)", "participants"),
    "E11": ("expired round token", "participants"),
    "E12": ("Byzantine fault (drops its packets to peers)", "participants"),
    "E13": ("replay of a peer's previous-round data", "participants"),
}
_PERCEPTION_STEPS = {
    "E1": _steps(1, 10, 10),
    "E2": _steps(1, 10, 10),
    "E3": _steps(1, 10, 10),
    "E4": _steps(0.1, 1.0, 10),
    "E5": _steps(0.1, 1.0, 10),
    "E6": _steps(0.1, 1.0, 10),
    "E7": _steps(10, 100, 10),
    "E8": (10, 20, 30, 40, 50, 60, 70, 80, 90, 95),
    "E9": (10, 20, 30, 40, 50, 60, 70, 80, 90, 95),
    "E14": (1.0, 2.0, 5.0, 10.0),
}


def _entries() -> dict[str, FaultEntry]:
    out = {}
    for fid, cls in PERCEPTION_FAULTS.items():
        out[fid] = FaultEntry(
            fid,
            cls.name or cls.__name__,
            str(cls.stage),
            cls.fault_class,
            cls.unit,
            tuple(cls.severity_range),
            _PERCEPTION_STEPS[fid],
        )
    for fid in TRANSMIT_FAULTS:
        name, unit = _TRANSMIT_META[fid]
        out[fid] = FaultEntry(
            fid,
            name,
            str(Stage.TRANSMIT),
            "communication",
            unit,
            (1.0, 16.0),
            (1.0, 2.0, 3.0, 4.0),
            severity_is_count=True,
        )
    return dict(sorted(out.items(), key=lambda kv: int(kv[0][1:])))


CATALOGUE: dict[str, FaultEntry] = _entries()
