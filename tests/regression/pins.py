"""What the pins measure, shared by the pin tests and ``regen_pins.py`` (one definition).

Every pinned value is the same on every x86-64 or arm64 CPU: the transcript pin holds the wire
log's layout (frames, their types and sizes: every field has a fixed width or a length fixed by
counts, so no float's value changes a size) and the round's verdicts, not the bytes (they carry
floats, whose last bits numpy's SIMD and OpenBLAS's kernels need not reproduce); the campaign pin
holds verdicts and counts exactly and floats to ``CAMPAIGN_RTOL``, far above the measured noise
across kernels (``regen_pins.py --check``) and far below any change of behaviour.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import tempfile
from pathlib import Path

import conclave_env
from conclave_env.protocol.wire import HEADER
from eval.runner import run_group
from eval.spec import CampaignSpec
from tests.helpers import play

PINS = Path(__file__).with_name("pins.json")

#: the seeded round whose wire transcript is pinned
TRANSCRIPT_SEED, TRANSCRIPT_ROUND = 0, 2

#: the pinned campaign: one quick-protocol run, four faults, both trust defenses
PINNED_SEVERITIES = {"E2": [3.0], "E6": [1.0], "E10": [1.0], "E14": [2.0]}


def _play_transcript(bank: Path) -> tuple[list, dict]:
    """Round ``TRANSCRIPT_ROUND``'s wire log and verdicts of a seeded all-honest episode."""
    env = conclave_env.parallel_env(defense="conclave", bank=bank, max_rounds=TRANSCRIPT_ROUND + 1)
    env.reset(seed=TRANSCRIPT_SEED)
    play(env, TRANSCRIPT_ROUND + 1)
    log = env.unwrapped.transcript()
    verdicts = {
        name: [bool(p.flagged), p.status, p.reason]
        for name, p in sorted(env.unwrapped.last_round.verdict.participants.items())
    }
    env.close()
    return log, verdicts


def transcript_layout(bank: Path) -> dict:
    """The pinned round's wire log without its floats: the frame count, total bytes, frames and
    bytes per message type, a sha256 over every frame's (round, sender, receiver, header) and
    the round's verdicts (flag, status, reason per participant)."""
    log, verdicts = _play_transcript(bank)
    h = hashlib.sha256()
    by_type: dict[str, list[int]] = {}
    for rnd, sender, receiver, data in log:
        magic, version, code, length = HEADER.unpack_from(data)
        h.update(f"{rnd}|{sender}|{receiver}|{magic.hex()}|{version}|{code}|{length}|".encode())
        h.update(f"{len(data)}\n".encode())
        count = by_type.setdefault(str(code), [0, 0])
        count[0] += 1
        count[1] += len(data)
    return {
        "frames": len(log),
        "bytes": sum(len(d) for *_, d in log),
        "by_type": by_type,
        "layout_sha256": h.hexdigest(),
        "verdicts": verdicts,
    }


def transcript_digest(bank: Path) -> str:
    """sha256 over the pinned round's whole wire log, bytes included (compared within one run:
    the bytes carry floats, so they are not stored)."""
    log, _ = _play_transcript(bank)
    h = hashlib.sha256()
    for rnd, sender, receiver, data in log:
        h.update(f"{rnd}|{sender}|{receiver}|{len(data)}|".encode())
        h.update(data)
    return h.hexdigest()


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


#: the campaign's floats' tolerance, relative. Measured differences (``regen_pins.py --check``):
#: 1.1e-13 between the CPU that first recorded the pin and an AVX2 one (AMD EPYC); 3.8e-11 with
#: the bank's trajectories moved by 1e-12 relative, 3.8e-8 with them moved by 1e-9 (no verdict
#: or count changed)
CAMPAIGN_RTOL = 1e-7
#: the columns that hold floats as space-separated text (each compared to the tolerance)
FLOAT_LISTS = ("honest_peaks",)


def same_value(a, b, rtol: float = CAMPAIGN_RTOL) -> bool:
    """Whether a campaign cell is unchanged: floats to ``rtol`` (NaN equals NaN), the rest
    exactly."""
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, bool | str) or isinstance(b, bool | str):
            return False
        x, y = float(a), float(b)
        if math.isnan(x) or math.isnan(y):
            return math.isnan(x) and math.isnan(y)
        return x == y or math.isclose(x, y, rel_tol=rtol, abs_tol=rtol)
    return a == b


def campaign_mismatches(got: list[dict], want: list[dict], rtol: float = CAMPAIGN_RTOL) -> list:
    """(test, column, pinned, now) for every cell that changed; test ids must match in order."""
    if [r["test_id"] for r in got] != [r["test_id"] for r in want]:
        return [("test ids", [r["test_id"] for r in want], [r["test_id"] for r in got])]
    out = []
    for g, w in zip(got, want, strict=True):
        for key in sorted(set(g) | set(w)):
            a, b = g.get(key), w.get(key)
            if key in FLOAT_LISTS and isinstance(a, str) and isinstance(b, str):
                xs, ys = a.split(), b.split()
                ok = len(xs) == len(ys) and all(
                    same_value(float(x), float(y), rtol) for x, y in zip(xs, ys, strict=True)
                )
            else:
                ok = same_value(a, b, rtol)
            if not ok:
                out.append((w.get("test_id"), key, b, a))
    return out


def campaign_noise(got: list[dict], want: list[dict]) -> float:
    """The largest relative difference between the two campaigns' floats."""
    worst = 0.0
    for g, w in zip(got, want, strict=True):
        for key, b in w.items():
            a = g.get(key)
            pairs = (
                zip(a.split(), b.split(), strict=False)
                if key in FLOAT_LISTS and isinstance(a, str)
                else [(a, b)]
            )
            for x, y in pairs:
                if isinstance(x, bool) or isinstance(x, str) and key not in FLOAT_LISTS:
                    continue
                try:
                    x, y = float(x), float(y)
                except (TypeError, ValueError):
                    continue
                if math.isfinite(x) and math.isfinite(y) and (x or y):
                    worst = max(worst, abs(x - y) / max(abs(x), abs(y)))
    return worst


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
