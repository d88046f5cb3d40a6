"""A new scene: two straight roads crossing at (50, 0), vehicles at constant speed.

Registered as ``scene="crossing"``: ``parallel_env(scene="crossing")`` after importing this file;
and as a map banks can be recorded on (``BankSpec(scene="crossing")``).
Its geometry moves the junction, so faults, actions, the CISs and the renderer follow it.
"""

from __future__ import annotations

import numpy as np

from conclave_env.scene import Scene, SceneGeometry, register_scene
from conclave_env.scene.bank import BankSpec, register_map
from conclave_env.scene.truth import FrameTable

ROAD_M = 150.0  # each road runs 150 m through the centre; vehicles loop around it


class CrossingScene(Scene):
    """Vehicle i drives along road i % 2 (east, then north) at its own constant speed."""

    geometry = SceneGeometry(center=(50.0, 0.0), radius=15.0, extent=75.0)
    scenes = 1000

    def __init__(self, n_cavs: int, frame_hz: int, max_vehicles: int) -> None:
        self.n_cavs, self.frame_hz, self.n = n_cavs, frame_hz, max_vehicles
        self._frame = 0

    def reset(self, scene_index: int) -> FrameTable:
        rng = np.random.default_rng(self.check_index(scene_index))
        self._start = rng.uniform(0.0, ROAD_M, self.n)  # metres along the road
        self._speed = rng.uniform(6.0, 12.0, self.n)  # m/s
        self._frame = 0
        return self._table()

    def advance(self, frames: int) -> FrameTable:
        tables = []
        for _ in range(frames):
            self._frame += 1
            tables.append(self._table())
        return FrameTable.stack(tables)

    def _table(self) -> FrameTable:
        t = self._frame / self.frame_hz
        s = (self._start + self._speed * t) % ROAD_M - ROAD_M / 2  # -75 .. 75 m from the centre
        north = np.arange(self.n) % 2 == 1
        heading = np.where(north, np.pi / 2, 0.0)
        xy = np.column_stack([np.where(north, 0.0, s), np.where(north, s, 0.0)])
        xy = xy + self.geometry.center_xy
        row = lambda a: np.asarray(a, dtype=float)[None]  # noqa: E731 - one frame
        return FrameTable(
            times=np.array([t]),
            ids=np.arange(self.n)[None],  # CAVs are vehicles 0 .. n_cavs - 1
            position=xy[None],
            heading=row(heading),
            speed=row(self._speed),
            length=row(np.full(self.n, 5.0)),
            width=row(np.full(self.n, 2.0)),
            cav_ids=np.arange(self.n_cavs)[None],
        )


@register_scene("crossing")
def crossing(config, bank) -> CrossingScene:
    """``scene="crossing"`` (``bank`` is unused: this scene computes its traffic)."""
    return CrossingScene(config.n_cavs, config.frame_hz, config.max_vehicles)


def record_crossing(spec: BankSpec) -> CrossingScene:
    """The traffic ``record_bank(BankSpec(scene="crossing", ...))`` records: scene k = reset(k)."""
    return CrossingScene(spec.n_cavs, spec.frame_hz, spec.max_vehicles)


register_map("crossing", CrossingScene.geometry, record_crossing)
