"""Shared fixtures: a small scene bank recorded once per session; no test touches the user cache."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# CI runs `pytest --hypothesis-profile=ci`: the same examples on every run (derandomized, no
# example database), so a red CI is reproducible; locally the default profile explores.
settings.register_profile(
    "ci",
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)

# never build the default (large) bank from a test: point the cache at a throwaway folder
os.environ.setdefault("CONCLAVE_CACHE", tempfile.mkdtemp(prefix="conclave-test-cache-"))

from conclave_env.scene.bank import BankSpec, record_bank  # noqa: E402

SMALL_BANK = BankSpec(scenes=2, duration_s=215.0)


@pytest.fixture(scope="session")
def small_bank(tmp_path_factory) -> Path:
    """Two recorded scenes of 215 s of default-scenario traffic."""
    folder = tmp_path_factory.mktemp("bank")
    record_bank(SMALL_BANK, folder, show_progress=False)
    return folder


@pytest.fixture(scope="session")
def short_bank(tmp_path_factory):
    """``short_bank(duration_s)``: one recorded scene of that many seconds, recorded once per
    session for every test module that asks for the same duration."""
    banks: dict[float, Path] = {}

    def get(duration_s: float) -> Path:
        if duration_s not in banks:
            folder = tmp_path_factory.mktemp("short-bank")
            spec = BankSpec(scenes=1, duration_s=duration_s)
            banks[duration_s] = record_bank(spec, folder, show_progress=False)
        return banks[duration_s]

    return get
