"""The intersection scene's constants and registration, without importing highway-env.

What shapes recorded traffic (the geometry, the simulation rate, the IDM settings) lives here,
so that a process replaying the scene bank never imports highway-env (about 70 MB and a second
of start-up: it brings matplotlib and pandas); ``conclave_env.scene.highway`` (the live
traffic) is imported only when a live scene is built, a bank is recorded or a road is drawn.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from conclave_env.scene.base import SceneGeometry, register_scene

if TYPE_CHECKING:
    from conclave_env.scene.highway import LiveScene

#: highway-env's intersection: the centre is the origin, approaches are 100 m long; the
#: renderer draws the 150 m square around the centre.
INTERSECTION = SceneGeometry(center=(0.0, 0.0), radius=20.0, extent=75.0)
SIMULATION_HZ = 15
#: Distinct live scenes: scene k runs highway-env with seed ``base_seed + k``.
LIVE_SCENES = 2**31 - 1
DEFAULT_SPAWN_PROBABILITY = 0.6
#: the seed of scene 0 of the default bank and of live scenes (scene k: this + k)
DEFAULT_BASE_SEED = 20240623
#: IDM distance wanted (m) and comfort accelerations (m/s^2), set as intersection-v0 does.
IDM_SETTINGS = (7, 6, -3)
#: Longitudinal position on the incoming lane where a (re-)entering CAV starts, metres.
CAV_ENTRY_LONGITUDINAL = 25.0
#: Seconds a vehicle may stand still inside the junction before it is towed away.
STALL_LIMIT_S = 5


def traffic_constants() -> dict:
    """Everything in this module that shapes recorded traffic (a bank's cache key covers it)."""
    return {
        "simulation_hz": SIMULATION_HZ,
        "cav_entry_longitudinal": CAV_ENTRY_LONGITUDINAL,
        "stall_limit_s": STALL_LIMIT_S,
        "idm": list(IDM_SETTINGS),
    }


def intersection_road():
    """highway-env's intersection road (lanes only, no vehicles), for drawing."""
    from conclave_env.scene.highway import intersection_road as road

    return road()


@register_scene("live")
def _live(config, bank) -> LiveScene:
    """``scene="live"``: highway-env steps inside the environment, seeded like the bank."""
    from conclave_env.scene.highway import LiveScene

    return LiveScene(
        config.n_cavs, config.frame_hz, config.max_vehicles, base_seed=DEFAULT_BASE_SEED
    )
