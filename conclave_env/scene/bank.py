"""The scene bank: highway-env traffic recorded once and replayed exactly.

Perception faults do not change traffic, so a recorded scene replays the same ground truth as
the live run that recorded it. A bank is a folder of ``scene_K.npz`` files plus ``bank.json``
(the recording parameters). The default bank is recorded on first use into the user cache
(``$CONCLAVE_CACHE`` or ``~/.cache/conclave-env``), written atomically so that an interrupted
recording leaves nothing half-written.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib.metadata import version
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from conclave_env.errors import ConfigError, SceneError
from conclave_env.io import atomic_write, atomic_write_text
from conclave_env.scene.base import Scene, SceneGeometry, register_scene
from conclave_env.scene.intersection import (
    DEFAULT_BASE_SEED,
    DEFAULT_SPAWN_PROBABILITY,
    INTERSECTION,
    intersection_road,
    traffic_constants,
)
from conclave_env.scene.truth import TABLE_FIELDS, FrameTable
from conclave_env.workers import FreshJobError, run_fresh

if TYPE_CHECKING:
    from conclave_env.scene.highway import LiveScene

BANK_FORMAT = 1
HIGHWAY_ENV_VERSION = version("highway-env")


#: maps a bank can be recorded on: name -> (geometry, road builder for drawing)
@dataclass(frozen=True)
class BankMap:
    """A map banks can be recorded on.

    ``live(spec)`` builds the live scene that computes the traffic a bank of ``spec`` records
    (scene ``k`` of the bank is its ``reset(k)``); ``geometry`` is what the replay gives the
    environment; ``road()`` draws its lanes (None: no lanes). ``module`` is imported by the
    recording workers first, so a map registered in an importable module records in parallel
    too (one registered in ``__main__`` records in the calling process).
    """

    geometry: SceneGeometry
    live: Callable[[BankSpec], Scene]
    road: Callable[[], Any] | None = None
    module: str | None = None


MAPS: dict[str, BankMap] = {}


def register_map(
    name: str,
    geometry: SceneGeometry,
    live: Callable[[BankSpec], Scene],
    road: Callable[[], Any] | None = None,
) -> None:
    """Let banks be recorded on map ``name`` (``BankSpec(scene=name)``): see BankMap."""
    if not isinstance(name, str) or not name:
        raise ConfigError("name", f"a map needs a non-empty name, got {name!r}")
    MAPS[name] = BankMap(geometry, live, road, getattr(live, "__module__", None))


@dataclass(frozen=True)
class BankSpec:
    """What a bank was recorded with; two banks with equal specs hold the same traffic."""

    scenes: int = 4
    duration_s: float = 660.0
    frame_hz: int = 5
    n_cavs: int = 4
    max_vehicles: int = 12
    base_seed: int = DEFAULT_BASE_SEED
    format: int = BANK_FORMAT
    #: the map the traffic runs on (a key of MAPS)
    scene: str = "intersection"
    spawn_probability: float = DEFAULT_SPAWN_PROBABILITY
    #: the highway-env version that recorded (or would record) the bank
    highway_env: str = HIGHWAY_ENV_VERSION

    @staticmethod
    def for_config(config) -> BankSpec:
        """The default bank's spec for a ScenarioConfig: its CAVs, frame rate and vehicles."""
        return BankSpec(
            n_cavs=config.n_cavs, frame_hz=config.frame_hz, max_vehicles=config.max_vehicles
        )

    def key(self) -> str:
        """A folder name that identifies this spec and everything else that shapes the traffic.

        Readable fields, then a digest of every spec field and the traffic constants of
        conclave_env/scene/highway.py: another map, spawn rate, highway-env version, stall
        limit or CAV entry point gives another folder, so a stale recording is never reused.
        """
        digest = hashlib.sha256(
            json.dumps([asdict(self), traffic_constants()], sort_keys=True).encode()
        ).hexdigest()[:12]
        return (
            f"bank-v{self.format}-{self.scene}-s{self.scenes}-d{int(self.duration_s)}"
            f"-hz{self.frame_hz}-c{self.n_cavs}-m{self.max_vehicles}-seed{self.base_seed}"
            f"-{digest}"
        )

    def scene_seed(self, index: int) -> int:
        """The highway-env seed of scene ``index``."""
        return self.base_seed + index


def cache_dir() -> Path:
    """Where the default bank lives."""
    root = os.environ.get("CONCLAVE_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "conclave-env"


def record_scene(spec: BankSpec, index: int) -> FrameTable:
    """Run highway-env live for one scene of the bank and return every truth frame."""
    if spec.scene not in MAPS:
        raise SceneError(f"cannot record map {spec.scene!r} (known: {sorted(MAPS)})")
    scene = MAPS[spec.scene].live(spec)
    if (scene.n_cavs, scene.frame_hz) != (spec.n_cavs, spec.frame_hz):
        raise SceneError(f"map {spec.scene!r}: its live scene gives another n_cavs or frame_hz")
    tables = [scene.reset(index)]
    for _ in range(int(round(spec.duration_s))):
        tables.append(scene.advance(spec.frame_hz))
    scene.close()
    return FrameTable.stack(tables)


def _live_intersection(spec: BankSpec) -> LiveScene:
    """highway-env's intersection, seeded ``spec.base_seed + k`` for scene ``k``."""
    from conclave_env.scene.highway import LiveScene

    return LiveScene(
        spec.n_cavs,
        spec.frame_hz,
        max_vehicles=spec.max_vehicles,
        spawn_probability=spec.spawn_probability,
        base_seed=spec.base_seed,
    )


register_map("intersection", INTERSECTION, _live_intersection, intersection_road)


def _record_to_file(spec: BankSpec, index: int, out: Path, module: str | None = None) -> int:
    """Record scene ``index`` into ``out`` atomically (``module`` registers the map first in a
    fresh worker)."""
    if module is not None and spec.scene not in MAPS:
        importlib.import_module(module)
    table = record_scene(spec, index)
    arrays = {f: getattr(table, f) for f in ("times", *TABLE_FIELDS, "cav_ids")}

    atomic_write(out / f"scene_{index}.npz", lambda fh: np.savez_compressed(fh, **arrays))
    return index


def _record_job(spec: dict, index: int, out: str, module: str | None) -> None:
    """A recording worker's job (conclave_env.workers.run_fresh: JSON arguments)."""
    _record_to_file(BankSpec(**spec), index, Path(out), module)


#: recording cost on one core of the reference machine (AMD EPYC, 2 cores): seconds of work
#: per simulated second of one scene, and a worker's start-up (importing highway-env)
RECORD_S_PER_SIM_S = 0.033
WORKER_START_S = 4.0


def recording_estimate(spec: BankSpec, scenes: int, workers: int) -> float:
    """About how long recording ``scenes`` scenes of ``spec`` takes with ``workers`` processes
    (s, on the reference machine's idle cores)."""
    rounds = -(-scenes // max(1, workers))
    start = WORKER_START_S if workers > 1 else 0.0
    return start + rounds * spec.duration_s * RECORD_S_PER_SIM_S


def record_bank(
    spec: BankSpec, out: Path, show_progress: bool = True, workers: int | None = None
) -> Path:
    """Record every scene of ``spec`` into folder ``out``; scenes already there are kept.

    Scenes are independent, so they are recorded in parallel (``workers`` processes, default:
    the CPU count), each in a fresh interpreter that imports only this package and the map's
    module, never the caller's ``__main__`` (conclave_env.workers.run_fresh): this works from a
    script without a main guard, a notebook or ``python -c``. A map registered in ``__main__``
    (a script or notebook) is recorded in this process. Each scene is written atomically, so a
    killed recording resumes where it stopped. With ``show_progress``, a line on stderr says
    what is recorded, where, and about how long it takes, then a progress bar follows.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "spec.json"
    if meta.exists() and json.loads(meta.read_text()) != asdict(spec):
        raise SceneError(f"{out} holds a bank recorded with other parameters")
    atomic_write_text(meta, json.dumps(asdict(spec), indent=1))
    todo = [k for k in range(spec.scenes) if not (out / f"scene_{k}.npz").exists()]
    module = MAPS[spec.scene].module if spec.scene in MAPS else None
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
    if module in (None, "__main__"):  # a fresh interpreter could not register the map
        workers = 1
    if show_progress and todo:
        estimate = recording_estimate(spec, len(todo), workers)
        print(
            f"conclave-env: recording {len(todo)} scene(s) of {spec.duration_s:g} s of "
            f"highway-env {spec.scene} traffic into {out}: about {_duration(estimate)} with "
            f"{workers} process(es) on idle cores, done once (later uses load the recording)",
            file=sys.stderr,
            flush=True,
        )
    with tqdm(
        total=len(todo),
        desc="recording scene bank",
        unit="scene",
        disable=not show_progress or not todo,
    ) as bar:
        if workers == 1:
            for k in todo:
                _record_to_file(spec, k, out)
                bar.update(1)
        else:
            jobs = [
                {"spec": asdict(spec), "index": k, "out": str(out), "module": module} for k in todo
            ]
            try:
                run_fresh(
                    "conclave_env.scene.bank:_record_job", jobs, workers, lambda i: bar.update(1)
                )
            except FreshJobError as exc:  # bank.json is not written: the bank stays incomplete
                raise SceneError(f"recording {out} failed: {exc}") from None
    # bank.json last: its presence means the bank is complete
    atomic_write_text(out / "bank.json", json.dumps(asdict(spec), indent=1))
    return out


def _duration(seconds: float) -> str:
    """``45 s`` or ``3 min``: an estimate's order, not its digits."""
    if seconds < 90:
        return f"{max(5, 5 * round(seconds / 5)):.0f} s"
    return f"{round(seconds / 60):.0f} min"


class SceneBank:
    """A recorded bank, loaded lazily scene by scene."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        meta = self.folder / "bank.json"
        try:
            self.spec = BankSpec(**json.loads(meta.read_text()))
        except (OSError, ValueError, TypeError) as exc:
            raise SceneError(f"{meta}: not a scene bank ({exc})") from exc
        self._cache: dict[int, FrameTable] = {}

    @staticmethod
    def default(spec: BankSpec | None = None, show_progress: bool = True) -> SceneBank:
        """The cached default bank, recorded on first use."""
        spec = spec or BankSpec()
        folder = cache_dir() / spec.key()
        if not (folder / "bank.json").exists():
            record_bank(spec, folder, show_progress)
        return SceneBank(folder)

    def scene(self, index: int) -> FrameTable:
        """Every truth frame of scene ``index``."""
        if index not in self._cache:
            path = self.folder / f"scene_{index}.npz"
            try:
                with np.load(path) as data:
                    self._cache[index] = FrameTable(
                        *(data[f] for f in ("times", *TABLE_FIELDS, "cav_ids"))
                    )
            except (OSError, KeyError, ValueError) as exc:
                raise SceneError(f"{path}: cannot read scene ({exc})") from exc
        return self._cache[index]


class BankScene(Scene):
    """Replays the recorded scenes of a bank through the Scene interface."""

    def __init__(self, bank: SceneBank) -> None:
        if bank.spec.scene not in MAPS:
            raise SceneError(f"{bank.folder}: unknown map {bank.spec.scene!r}")
        self.bank = bank
        self.geometry, self._road = MAPS[bank.spec.scene].geometry, MAPS[bank.spec.scene].road
        self.frame_hz = bank.spec.frame_hz
        self.n_cavs = bank.spec.n_cavs
        self.scenes = bank.spec.scenes
        self.duration_s = bank.spec.duration_s
        self._table: FrameTable | None = None
        self._frame = 0
        self.scene_index = 0

    def road(self):
        """The map's highway-env road, for drawing its lanes (None: the map draws none)."""
        return self._road() if self._road is not None else None

    @property
    def time(self) -> float:
        return self._frame / self.frame_hz

    def reset(self, scene_index: int) -> FrameTable:
        """Start replaying scene ``scene_index`` from its first frame."""
        self.scene_index = self.check_index(scene_index)
        self._table = self.bank.scene(self.scene_index)
        self._frame = 0
        return self._table.slice(0, 1)

    def advance(self, frames: int) -> FrameTable:
        """The next ``frames`` recorded frames."""
        assert self._table is not None, "reset() first"
        stop = self._frame + frames
        if stop >= len(self._table):
            raise SceneError(
                f"scene bank holds {self.bank.spec.duration_s:g} s; the episode ran past its end"
            )
        out = self._table.slice(self._frame + 1, stop + 1)
        self._frame = stop
        return out


@register_scene("bank")
def _bank(config, bank) -> BankScene:
    """``scene="bank"``: the environment's bank (default: recorded on first use), replayed."""
    bank = bank()
    spec = bank.spec
    if (spec.n_cavs, spec.frame_hz) != (config.n_cavs, config.frame_hz):
        raise ConfigError("bank", "the bank was recorded for another n_cavs or frame_hz")
    return BankScene(bank)
