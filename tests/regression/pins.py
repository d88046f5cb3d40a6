"""What the pins measure, shared by the pin tests and ``regen_pins.py`` (one definition)."""

from __future__ import annotations

import contextlib
import hashlib
import json
import tempfile
from pathlib import Path

import numpy as np

import conclave_env
from eval.runner import run_group
from eval.spec import CampaignSpec

PINS = Path(__file__).with_name("pins.json")

#: the seeded round whose wire transcript is pinned
TRANSCRIPT_SEED, TRANSCRIPT_ROUND = 0, 2

#: the pinned campaign: one quick-protocol run, four faults, both trust defenses
PINNED_SEVERITIES = {"E2": [3.0], "E6": [1.0], "E10": [1.0], "E14": [2.0]}


def transcript_digest(bank: Path) -> dict:
    """sha256 over round ``TRANSCRIPT_ROUND``'s wire log (round, sender, receiver, bytes)."""
    env = conclave_env.parallel_env(defense="conclave", bank=bank, max_rounds=TRANSCRIPT_ROUND + 1)
    env.reset(seed=TRANSCRIPT_SEED)
    for _ in range(TRANSCRIPT_ROUND + 1):
        env.step({a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents})
    log = env.unwrapped.transcript()
    h = hashlib.sha256()
    for rnd, sender, receiver, data in log:
        h.update(f"{rnd}|{sender}|{receiver}|{len(data)}|".encode())
        h.update(data)
    env.close()
    return {"frames": len(log), "bytes": sum(len(d) for *_, d in log), "sha256": h.hexdigest()}


def pinned_spec() -> CampaignSpec:
    return CampaignSpec.create(
        "quick",
        faults=list(PINNED_SEVERITIES),
        defenses=["conclave", "trupercept"],
        runs=1,
        severities=PINNED_SEVERITIES,
    )


def pinned_campaign(bank: Path, one_unit: bool = False) -> list[dict]:
    """Every test's row of the pinned campaign (wall time dropped), JSON-ready, by test id.

    ``one_unit``: both defenses' tests in one work unit (what a paper-sized campaign runs:
    their no-trust fusions shared, eval/shadow.py) instead of one unit per defense.
    """
    spec = pinned_spec()
    rows = []
    units = (
        [spec.tests()]
        if one_unit
        else [[t for t in spec.tests() if t.defense == d] for d in spec.defenses]
    )
    for tests in units:
        rows += [row for row, _ in run_group(spec, tests, bank)]
    for row in rows:
        row.pop("wall_s", None)
    rows = json.loads(json.dumps(rows))  # the types the pin file holds (inf/NaN as JSON floats)
    return sorted(rows, key=lambda r: r["test_id"])


@contextlib.contextmanager
def regen_bank(argv: list[str]):
    """The test bank for the regen scripts: ``argv[1]`` if given (recorded there if absent),
    else a temporary folder removed afterwards."""
    from conclave_env.scene.bank import record_bank
    from tests.conftest import SMALL_BANK

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(argv[1]) if len(argv) > 1 else Path(tmp) / "bank"
        yield record_bank(SMALL_BANK, folder, show_progress=True)  # no-op if recorded


def load() -> dict:
    return json.loads(PINS.read_text())
