"""Live ground truth: highway-env's intersection with continuous traffic and persistent CAVs.

highway-env spawns and removes its own vehicles as ``intersection-v0`` does. The CAVs are
highway-env IDM vehicles too, so they obey the same right-of-way regulation; they are never
cleared: a CAV that reaches the end of its exit re-enters on another approach with a new route,
keeping its identity. Crashed non-CAV vehicles are towed away at the next clearing (once per
simulated second) and a crashed CAV re-enters like a leaving one. highway-env's IDM traffic can
gridlock inside the junction (vehicles on crossing lanes wait on each other forever, seen within
two minutes in plain ``intersection-v0``); a vehicle that has stood still inside the junction for
``STALL_LIMIT_S`` is towed away too (a CAV re-enters). So traffic never ends the episode.
"""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np

from conclave_env.scene.base import Scene
from conclave_env.scene.intersection import (
    CAV_ENTRY_LONGITUDINAL,
    DEFAULT_SPAWN_PROBABILITY,
    IDM_SETTINGS,
    INTERSECTION,
    LIVE_SCENES,
    SIMULATION_HZ,
    STALL_LIMIT_S,
)
from conclave_env.scene.regulation import FastRegulatedRoad, FastRoadNetwork
from conclave_env.scene.truth import FrameTable

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from highway_env.envs.intersection_env import IntersectionEnv
    from highway_env.vehicle.behavior import IDMVehicle


class _TrafficEnv(IntersectionEnv):
    """highway-env's IntersectionEnv with persistent CAVs and no ego agent."""

    def __init__(self, n_cavs: int, max_vehicles: int, spawn_probability: float) -> None:
        self._n_cavs = n_cavs
        self._max_vehicles = max_vehicles
        super().__init__(
            config={
                "duration": 1e9,
                "policy_frequency": 1,
                "simulation_frequency": SIMULATION_HZ,
                "spawn_probability": spawn_probability,
                "controlled_vehicles": 0,
                "offscreen_rendering": True,
            },
            render_mode="rgb_array",
        )
        self.cavs: list[IDMVehicle | None] = []
        self.cav_truth_ids: list[int] = []

    #: highway-env's road with pruned searches (conclave_env/scene/regulation.py); False runs
    #: highway-env's own classes (the same traffic, slower)
    fast_road = True

    def _make_road(self) -> None:
        super()._make_road()
        if self.fast_road:
            self.road.__class__ = FastRegulatedRoad
            self.road.network.__class__ = FastRoadNetwork

    def define_spaces(self) -> None:
        """No ego agent: highway-env's observation and action spaces are not used."""

    def reset(self, *, seed: int | None = None, options: dict | None = None):  # type: ignore[override]
        """Seed highway-env's generator and build the traffic; there is no observation."""
        if seed is None and self.road is None:
            return None, {}  # the constructor's implicit reset: wait for a seeded one
        gymnasium.Env.reset(self, seed=seed)  # seeds self.np_random
        self.time = self.steps = 0
        self.done = False
        self._reset()
        return None, {}

    def _make_vehicles(self, n_vehicles: int = 10) -> None:
        vehicle_type = IDMVehicle
        vehicle_type.DISTANCE_WANTED, vehicle_type.COMFORT_ACC_MAX, vehicle_type.COMFORT_ACC_MIN = (
            IDM_SETTINGS
        )
        for t in range(n_vehicles - 1):
            self._spawn_vehicle(np.linspace(0, 80, n_vehicles)[t])
        for _ in range(3 * SIMULATION_HZ):
            self.road.act()
            self.road.step(1 / SIMULATION_HZ)
        self.controlled_vehicles = []
        self.cavs = [None] * self._n_cavs
        self.cav_truth_ids = [-1] * self._n_cavs
        for slot in range(self._n_cavs):
            self._enter_cav(slot, approach=slot % 4)

    def _enter_cav(self, slot: int, approach: int | None = None) -> bool:
        """Place CAV ``slot`` on an approach (its own if given, else a random clear one)."""
        approaches = [approach] if approach is not None else list(self.np_random.permutation(4))
        for origin in approaches:
            lane = self.road.network.get_lane((f"o{origin}", f"ir{origin}", 0))
            position = lane.position(CAV_ENTRY_LONGITUDINAL, 0.0)
            others = [v for v in self.road.vehicles if v is not self.cavs[slot]]
            if approach is None and any(np.linalg.norm(v.position - position) < 15 for v in others):
                continue
            exits = [e for e in range(4) if e != origin]
            destination = exits[int(self.np_random.integers(len(exits)))]
            vehicle = IDMVehicle.make_on_lane(
                self.road, (f"o{origin}", f"ir{origin}", 0), CAV_ENTRY_LONGITUDINAL, speed=8.0
            )
            vehicle.plan_route_to(f"o{destination}")
            vehicle.randomize_behavior()
            old = self.cavs[slot]
            if old is not None and old in self.road.vehicles:
                self.road.vehicles.remove(old)
            self.road.vehicles.append(vehicle)
            self.cavs[slot] = vehicle
            if self.cav_truth_ids[slot] < 0:
                self.cav_truth_ids[slot] = slot  # CAVs own truth ids 0..C-1
            vehicle.conclave_id = self.cav_truth_ids[slot]
            return True
        return False

    def _spawn_vehicle(self, *args, **kwargs):  # type: ignore[override]
        if len(self.road.vehicles) >= self._max_vehicles:
            return None
        vehicle = super()._spawn_vehicle(*args, **kwargs)
        if vehicle is not None:
            vehicle.conclave_id = self._next_id
            self._next_id += 1
        return vehicle

    def _reset(self) -> None:
        self._next_id = self._n_cavs
        super()._reset()

    def _clear_vehicles(self) -> None:
        """Once per second: remove leaving, crashed and stalled vehicles; CAVs re-enter."""
        cavs = {id(v) for v in self.cavs if v is not None}
        keep = []
        for vehicle in self.road.vehicles:
            stalled = self._update_stall(vehicle)
            if id(vehicle) in cavs:
                keep.append(vehicle)
                continue
            if vehicle.crashed or vehicle.route is None or stalled or self._is_leaving(vehicle):
                continue
            keep.append(vehicle)
        self.road.vehicles = keep
        for slot, vehicle in enumerate(self.cavs):
            if vehicle is None:
                continue
            if (
                vehicle.crashed
                or self._is_leaving(vehicle)
                or self._stall_of(vehicle) >= STALL_LIMIT_S
            ):
                self._enter_cav(slot)

    @staticmethod
    def _stall_of(vehicle) -> int:
        return getattr(vehicle, "conclave_stall", 0)

    def _update_stall(self, vehicle) -> bool:
        """Count the seconds a vehicle has stood still inside the junction."""
        inside = vehicle.lane_index[0].startswith("ir")
        if inside and abs(vehicle.speed) < 0.5:
            vehicle.conclave_stall = self._stall_of(vehicle) + 1
        else:
            vehicle.conclave_stall = 0
        return vehicle.conclave_stall >= STALL_LIMIT_S

    @staticmethod
    def _is_leaving(vehicle) -> bool:
        lane_index = vehicle.lane_index
        return (
            "il" in lane_index[0]
            and "o" in lane_index[1]
            and vehicle.lane.local_coordinates(vehicle.position)[0]
            >= vehicle.lane.length - 4 * vehicle.LENGTH
        )


def intersection_road():
    """highway-env's intersection road (lanes only, no vehicles), for drawing."""
    env = _TrafficEnv(0, 1, 0.0)
    env._make_road()
    road = env.road
    env.close()
    return road


class LiveScene(Scene):
    """Ground truth from highway-env, advanced inside the environment, frame by frame.

    Scene ``k`` is highway-env's intersection seeded with ``base_seed + k``.
    """

    geometry = INTERSECTION
    scenes = LIVE_SCENES

    def __init__(
        self,
        n_cavs: int,
        frame_hz: int,
        max_vehicles: int = 12,
        spawn_probability: float = DEFAULT_SPAWN_PROBABILITY,
        base_seed: int = 0,
    ) -> None:
        if SIMULATION_HZ % frame_hz:
            raise ValueError(f"frame_hz must divide {SIMULATION_HZ}")
        self.n_cavs = n_cavs
        self.frame_hz = frame_hz
        self.max_vehicles = max_vehicles
        self.base_seed = base_seed
        self._env = _TrafficEnv(n_cavs, max_vehicles, spawn_probability)
        self._sim_steps_per_frame = SIMULATION_HZ // frame_hz
        self.time = 0.0
        self._frame = 0

    @property
    def highway_env(self) -> IntersectionEnv:
        """The underlying highway-env environment (for rendering)."""
        return self._env

    def reset(self, scene_index: int) -> FrameTable:
        """Start new traffic from seed ``base_seed + scene_index``; returns the frame at time 0."""
        self._env.reset(seed=self.base_seed + self.check_index(scene_index))
        self.time = 0.0
        self._frame = 0
        return self._snapshot()

    def advance(self, frames: int) -> FrameTable:
        """Simulate ``frames`` truth frames and return them (time after each)."""
        tables = []
        env = self._env
        dt = 1.0 / SIMULATION_HZ
        for _ in range(frames):
            for _ in range(self._sim_steps_per_frame):
                env.road.act()
                env.road.step(dt)
                env.steps += 1
            self._frame += 1
            self.time = self._frame / self.frame_hz
            env.time = self.time
            if self._frame % self.frame_hz == 0:
                # highway-env clears and spawns once per policy step (1 s), as intersection-v0
                env._clear_vehicles()
                env._spawn_vehicle(spawn_probability=env.config["spawn_probability"])
            tables.append(self._snapshot())
        return FrameTable.stack(tables)

    def _snapshot(self) -> FrameTable:
        vehicles = self._env.road.vehicles
        m = len(vehicles)
        ids = np.fromiter((v.conclave_id for v in vehicles), dtype=np.int64, count=m)
        position = np.array([v.position for v in vehicles], dtype=np.float64).reshape(m, 2)
        heading = np.fromiter((v.heading for v in vehicles), dtype=np.float64, count=m)
        speed = np.fromiter((v.speed for v in vehicles), dtype=np.float64, count=m)
        length = np.fromiter((v.LENGTH for v in vehicles), dtype=np.float64, count=m)
        width = np.fromiter((v.WIDTH for v in vehicles), dtype=np.float64, count=m)
        cav_ids = np.array(
            [v.conclave_id if v is not None else -1 for v in self._env.cavs], dtype=np.int64
        )
        return FrameTable(
            np.array([self.time]),
            ids[None],
            position[None],
            heading[None],
            speed[None],
            length[None],
            width[None],
            cav_ids[None],
        )

    def road(self):
        """The live highway-env road (its lanes; the renderer draws vehicles from the truth)."""
        return self._env.road if self._env.road is not None else intersection_road()

    def close(self) -> None:
        self._env.close()
