"""The campaign folder: results.csv appended test by test, safe to kill and resume.

Each finished test is one line written with a single ``write`` and flushed to disk, so a
campaign killed at any moment (SIGKILL included) leaves whole lines plus at most one partial
last line, which ``load_rows`` drops. ``campaign.json`` records the spec; a folder resumes only
the campaign it was started with.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

from conclave_env.errors import ConclaveError
from conclave_env.io import atomic_write_text
from eval.spec import CampaignSpec

COLUMNS = [
    "test_id",
    "defense",
    "fault",
    "fault_class",
    "severity",
    "run",
    "seed",
    "start_s",
    "targets",
    "detected",
    "ttd_s",
    "detected_by",
    "peak_ratio",
    "rmse_m",
    "rmse_no_trust_m",
    "ghosts",
    "missed",
    "honest",
    "false_alarms",
    "honest_peak_ratio",
    "honest_peaks",
    "wall_s",
]
RESULTS = "results.csv"
TRACES = "traces.jsonl"
SPEC = "campaign.json"


class StoreError(ConclaveError):
    """A results folder that cannot hold or resume this campaign."""


def open_folder(folder: Path, spec: CampaignSpec, resume: bool) -> set[str]:
    """Prepare ``folder`` for ``spec``; returns the ids of tests already finished there."""
    folder.mkdir(parents=True, exist_ok=True)
    spec_path = folder / SPEC
    results = folder / RESULTS
    if spec_path.exists() or results.exists():
        if not resume:
            raise StoreError(f"{folder} already holds a campaign: use --resume or another --out")
        if spec_path.exists():
            old = json.loads(spec_path.read_text())
            if old.get("fingerprint") != spec.fingerprint():
                raise StoreError(f"{folder} holds another campaign (different spec); not resuming")
    atomic_write_text(
        spec_path,
        json.dumps({"fingerprint": spec.fingerprint(), "spec": spec.to_json()}, indent=1),
    )
    done = {row["test_id"] for row in load_rows(folder)}
    _truncate_partial_line(results)
    _truncate_partial_line(folder / TRACES)
    if not results.exists() or results.stat().st_size == 0:
        with open(results, "w", newline="") as fh:
            fh.write(",".join(COLUMNS) + "\n")
    return done


def _truncate_partial_line(path: Path) -> None:
    """Drop a last line that a kill left without its newline."""
    if not path.exists() or path.stat().st_size == 0:
        return
    data = path.read_bytes()
    if data.endswith(b"\n"):
        return
    with open(path, "r+b") as fh:
        fh.truncate(data.rfind(b"\n") + 1)


def load_rows(folder: Path) -> list[dict]:
    """Every complete row of results.csv (a partial last line is ignored)."""
    path = folder / RESULTS
    if not path.exists():
        return []
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return list(csv.DictReader(io.StringIO(text)))


class Appender:
    """Appends rows and traces durably, one line per write."""

    def __init__(self, folder: Path) -> None:
        self._results = open(folder / RESULTS, "a", newline="")
        self._traces = open(folder / TRACES, "a")

    def add(self, row: dict, trace: dict | None) -> None:
        buf = io.StringIO()
        csv.DictWriter(buf, COLUMNS, extrasaction="ignore", lineterminator="\n").writerow(row)
        if trace is not None:  # the trace first: a row present means its trace is too
            self._traces.write(json.dumps(trace) + "\n")
            self._traces.flush()
        self._results.write(buf.getvalue())
        self._results.flush()
        os.fsync(self._results.fileno())

    def close(self) -> None:
        self._results.close()
        self._traces.close()


def load_traces(folder: Path) -> list[dict]:
    path = folder / TRACES
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
