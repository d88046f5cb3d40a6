"""highway-env's right-of-way regulation with each vehicle's trajectory predicted once.

``RegulatedRoad.enforce_road_rules`` predicts both vehicles' constant-speed trajectories for
every pair, so each trajectory is recomputed N - 1 times per regulation step. Nothing changes a
trajectory during the pass (yielding sets a target speed, not the speed), so this subclass
predicts each vehicle once, runs highway-env's spherical pre-check for all pairs at once, and
calls highway-env's own rectangle test only where the pre-check passes. The decisions are
identical (tested against the original).
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.road.regulation import RegulatedRoad
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle

HORIZON_S = 3
STEP_S = 0.25


class FastRegulatedRoad(RegulatedRoad):
    """RegulatedRoad whose conflict search shares trajectory predictions."""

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
