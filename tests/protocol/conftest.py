"""Shared helpers for the protocol tests: small scenarios and real encoded messages."""

from __future__ import annotations

import numpy as np
import pytest

from conclave_env.defense.base import ParticipantInfo
from conclave_env.protocol import ConclaveProtocol
from conclave_env.report import SensingReport, TrackSet


def roster(cavs: int = 4, cises: int = 2) -> tuple[ParticipantInfo, ...]:
    return tuple(ParticipantInfo(f"cav_{i}", "cav", ()) for i in range(cavs)) + tuple(
        ParticipantInfo(f"cis_{i}", "cis", ()) for i in range(cises)
    )


def make_reports(names, rnd: int, rng: np.random.Generator, k: int = 3) -> dict:
    out = {}
    for name in names:
        tracks = TrackSet(
            rng.normal(size=(k, 2)) * 30,
            np.tile(np.eye(2), (k, 1, 1)) * rng.random(),
            rng.normal(size=(k, 2)),
            np.ones((k, 2)) * 4.5,
            rng.normal(size=k),
            rng.random(k),
        )
        out[name] = SensingReport(
            name,
            rnd,
            float(rnd),
            rng.normal(size=3),
            np.eye(2) * 0.3,
            float(rng.random() * 10),
            tracks,
        )
    return out


class Scenario:
    """A protocol, its roster and a report generator, with round-by-round helpers."""

    def __init__(self, cavs: int = 4, cises: int = 2, seed: int = 0, k: int = 3, **kw) -> None:
        self.participants = roster(cavs, cises)
        self.names = [p.name for p in self.participants]
        self.proto = ConclaveProtocol(**kw)
        self.proto.reset(self.participants, np.random.default_rng(seed))
        self.data = np.random.default_rng(seed + 1000)
        self.k = k

    def step(self, rnd: int, faults: tuple = (), dt: float = 1.0):
        reps = make_reports(self.names, rnd, self.data, self.k)
        return self.proto.run_round(rnd, rnd * dt, reps, faults)


@pytest.fixture
def scenario():
    return Scenario
