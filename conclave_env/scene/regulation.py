"""highway-env's road with its per-step searches pruned, deciding exactly as highway-env does.

Three searches dominate a highway-env step, and each repeats work or tests what cannot pass:

- ``RegulatedRoad.enforce_road_rules`` predicts both vehicles' constant-speed trajectories for
  every pair, so each trajectory is recomputed N - 1 times per regulation step. Nothing changes a
  trajectory during the pass (yielding sets a target speed, not the speed), so each vehicle is
  predicted once, highway-env's spherical pre-check runs for all pairs at once, and highway-env's
  own rectangle test runs only where the pre-check passes.
- ``RoadNetwork.get_closest_lane_index`` (every vehicle, every substep) evaluates highway-env's
  ``distance_with_heading`` on every lane of the network. That distance is at least the
  Euclidean distance from the position to the lane's geometry, and a cheap lower bound of the
  latter (distance to the lane's line and bounding box, or to its circle) rules most lanes out:
  lanes are evaluated by highway-env's own method in increasing bound order until the bound
  exceeds the best distance found, and the argmin is taken in highway-env's lane order.
- ``Road.step``'s collision pass (every pair, every substep) and ``Road.neighbour_vehicles``
  (every vehicle, every substep) call highway-env's tests on every pair; a pair whose distance
  clearly fails highway-env's own first condition is skipped, since that call would change
  nothing.

Every skipped evaluation is one highway-env would have computed and discarded: a bound must
exceed the deciding value by ``MARGIN_M`` (far above the rounding of either side) before
anything is skipped, and every decision is made by highway-env's own code on its own floats.
Traffic is identical to highway-env's (tested against the original classes).
"""

from __future__ import annotations

import math

import numpy as np
from highway_env import utils
from highway_env.road.lane import CircularLane, StraightLane
from highway_env.road.regulation import RegulatedRoad
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.objects import Landmark

HORIZON_S = 3
STEP_S = 0.25
#: how far (metres) a bound must exceed the deciding value before an evaluation is skipped
MARGIN_M = 1e-6


def _lane_bound(lane):
    """A function (x, y) -> a lower bound of the Euclidean distance to ``lane``'s geometry."""
    if type(lane) is StraightLane:
        sx, sy = float(lane.start[0]), float(lane.start[1])
        ex, ey = float(lane.end[0]), float(lane.end[1])
        lx, ly = float(lane.direction_lateral[0]), float(lane.direction_lateral[1])
        x0, x1, y0, y1 = min(sx, ex), max(sx, ex), min(sy, ey), max(sy, ey)

        def straight(x: float, y: float) -> float:
            bx = x0 - x if x < x0 else (x - x1 if x > x1 else 0.0)
            by = y0 - y if y < y0 else (y - y1 if y > y1 else 0.0)
            return max(abs((x - sx) * lx + (y - sy) * ly), math.hypot(bx, by))

        return straight
    if type(lane) is CircularLane:
        cx, cy, radius = float(lane.center[0]), float(lane.center[1]), float(lane.radius)

        def circular(x: float, y: float) -> float:
            return abs(math.hypot(x - cx, y - cy) - radius)

        return circular
    return lambda x, y: 0.0  # another lane type: always evaluated


def _lane_filter(lane, margin: float):
    """A function (x, y) -> False only where ``lane.on_lane(..., margin)`` is surely False."""
    if type(lane) is StraightLane:
        sx, sy = float(lane.start[0]), float(lane.start[1])
        dx, dy = float(lane.direction[0]), float(lane.direction[1])
        lx, ly = float(lane.direction_lateral[0]), float(lane.direction_lateral[1])
        half = float(lane.width) / 2 + margin + MARGIN_M
        lo = -lane.VEHICLE_LENGTH - MARGIN_M
        hi = float(lane.length) + lane.VEHICLE_LENGTH + MARGIN_M

        def straight(x: float, y: float) -> bool:
            rx, ry = x - sx, y - sy
            s = rx * dx + ry * dy
            return abs(rx * lx + ry * ly) <= half and lo <= s <= hi

        return straight
    if type(lane) is CircularLane:
        cx, cy, radius = float(lane.center[0]), float(lane.center[1]), float(lane.radius)
        half = float(lane.width) / 2 + margin + MARGIN_M

        def circular(x: float, y: float) -> bool:
            return abs(radius - math.hypot(x - cx, y - cy)) <= half

        return circular
    return lambda x, y: True


class FastRoadNetwork(RoadNetwork):
    """RoadNetwork whose closest-lane search evaluates only the lanes that can be closest.

    The lanes are read at the first search; the network must not change afterwards (highway-env
    builds it once, in ``_make_road``).
    """

    def _lane_table(self) -> tuple[list, list, list]:
        table = self.__dict__.get("_conclave_lanes")
        if table is None:
            indexes, lanes, bounds = [], [], []
            for _from, to_dict in self.graph.items():
                for _to, group in to_dict.items():
                    for _id, lane in enumerate(group):
                        indexes.append((_from, _to, _id))
                        lanes.append(lane)
                        bounds.append(_lane_bound(lane))
            table = self._conclave_lanes = (indexes, lanes, bounds)
        return table

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None):
        indexes, lanes, bounds = self._lane_table()
        x, y = float(position[0]), float(position[1])
        low = [bound(x, y) for bound in bounds]
        best = math.inf
        values = {}
        for k in sorted(range(len(low)), key=low.__getitem__):
            if low[k] > best + MARGIN_M:
                break  # every later lane is at least this far
            d = lanes[k].distance_with_heading(position, heading)
            values[k] = d
            if d < best:
                best = d
        # the lanes not evaluated are farther than the best: highway-env's argmin, its order
        distances = [values.get(k, math.inf) for k in range(len(lanes))]
        return indexes[int(np.argmin(distances))]


class FastRegulatedRoad(RegulatedRoad):
    """RegulatedRoad whose conflict, collision and neighbour searches skip what cannot pass."""

    def enforce_road_rules(self) -> None:
        for v in self.vehicles:
            if getattr(v, "is_yielding", False):
                if v.yield_timer >= self.YIELD_DURATION * self.REGULATION_FREQUENCY:
                    v.target_speed = v.lane.speed_limit
                    delattr(v, "color")
                    v.is_yielding = False
                else:
                    v.yield_timer += 1
        vehicles = self.vehicles
        n = len(vehicles)
        if n < 2:
            return
        times = np.arange(STEP_S, HORIZON_S, STEP_S)
        preds = [v.predict_trajectory_constant_speed(times) for v in vehicles]
        pos = np.array([np.asarray(p[0]) for p in preds])  # (N, T, 2)
        heads = np.array([np.asarray(p[1]) for p in preds])  # (N, T)
        lengths = np.array([v.LENGTH for v in vehicles])
        dist = np.linalg.norm(pos[:, None] - pos[None, :], axis=-1)  # (N, N, T)
        close = dist <= lengths[:, None, None]  # the pre-check uses v1's length
        for i in range(n - 1):
            for j in range(i + 1, n):
                steps = np.flatnonzero(close[i, j])
                if not len(steps):
                    continue
                v1, v2 = vehicles[i], vehicles[j]
                if not any(
                    utils.rotated_rectangles_intersect(
                        (pos[i, t], 1.5 * v1.LENGTH, 0.9 * v1.WIDTH, heads[i, t]),
                        (pos[j, t], 1.5 * v2.LENGTH, 0.9 * v2.WIDTH, heads[j, t]),
                    )
                    for t in steps
                ):
                    continue
                yielding = self.respect_priorities(v1, v2)
                if (
                    yielding is not None
                    and isinstance(yielding, ControlledVehicle)
                    and not isinstance(yielding, MDPVehicle)
                ):
                    yielding.color = self.YIELDING_COLOR
                    yielding.target_speed = 0
                    yielding.is_yielding = True
                    yielding.yield_timer = 0

    def step(self, dt: float) -> None:
        """RegulatedRoad.step then Road.step, skipping pairs beyond the spherical pre-check.

        ``RoadObject._is_colliding`` returns "no collision" without side effects when the
        centres are farther apart than (diagonal_1 + diagonal_2) / 2 + speed_1 dt; such pairs
        are not handed to ``handle_collisions``. Positions do not change during the pass.
        """
        self.steps += 1
        if self.steps % int(1 / dt / self.REGULATION_FREQUENCY) == 0:
            self.enforce_road_rules()
        vehicles = self.vehicles
        for vehicle in vehicles:
            vehicle.step(dt)
        xy = [(float(v.position[0]), float(v.position[1])) for v in vehicles]
        half = [float(v.diagonal) / 2 for v in vehicles]
        for i, vehicle in enumerate(vehicles):
            xi, yi = xy[i]
            reach = half[i] + float(vehicle.speed) * dt + MARGIN_M
            for j in range(i + 1, len(vehicles)):
                xj, yj = xy[j]
                if math.hypot(xj - xi, yj - yi) > reach + half[j]:
                    continue
                vehicle.handle_collisions(vehicles[j], dt)
            for other in self.objects:
                vehicle.handle_collisions(other, dt)

    def neighbour_vehicles(self, vehicle, lane_index=None):
        """Road.neighbour_vehicles, skipping vehicles surely off the lane (same result)."""
        if self.neighbour_vehicles_connected_lanes:
            return super().neighbour_vehicles(vehicle, lane_index)
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        filters = self.__dict__.setdefault("_conclave_filters", {})
        near = filters.get(id(lane))
        if near is None:
            near = filters[id(lane)] = (lane, _lane_filter(lane, 1))
        near = near[1]
        s_front = s_rear = None
        v_front = v_rear = None
        for v in self.vehicles + self.objects:
            if v is vehicle or isinstance(v, Landmark):
                continue
            if not near(float(v.position[0]), float(v.position[1])):
                continue
            s_v, lat_v = lane.local_coordinates(v.position)
            if not lane.on_lane(v.position, s_v, lat_v, margin=1):
                continue
            if s <= s_v and (s_front is None or s_v <= s_front):
                s_front = s_v
                v_front = v
            if s_v < s and (s_rear is None or s_v > s_rear):
                s_rear = s_v
                v_rear = v
        return v_front, v_rear
