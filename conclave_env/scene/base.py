"""The scene interface: where a round's ground truth comes from, live or recorded.

A scene hands the environment truth frames (``FrameTable``) and says where the intersection is
(``SceneGeometry``); the environment, the faults and the renderer take the geometry from the
scene, never from module constants. Scene kinds are registered by name with
``register_scene``; ``parallel_env(scene=name)`` builds one. The built-in kinds are "live"
(conclave_env/scene/highway.py) and "bank" (conclave_env/scene/bank.py).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from conclave_env.errors import ConfigError
from conclave_env.registry import SCENE_GROUP, Registry
from conclave_env.scene.truth import FrameTable

if TYPE_CHECKING:
    from conclave_env.config import ScenarioConfig
    from conclave_env.scene.bank import SceneBank


@dataclass(frozen=True)
class SceneGeometry:
    """Where the junction is: faults and actions aim at it, the renderer frames it.

    center: (x, y) of the junction centre, metres. radius: the junction's radius, metres (a
    ghost inserted "at the intersection" lands within it). extent: half the side of the square
    around ``center`` that the renderer draws, metres.
    """

    center: tuple[float, float]
    radius: float
    extent: float

    @property
    def center_xy(self) -> np.ndarray:
        """``center`` as a float array of shape (2,)."""
        return np.array(self.center, dtype=float)


class Scene(ABC):
    """Ground truth for one environment: ``reset(k)`` starts scene k, ``advance`` plays it on.

    Subclasses set ``geometry``, ``frame_hz`` (truth frames per simulated second), ``n_cavs``
    (CAV slots, ``cav_ids`` columns of every table), ``scenes`` (how many scene indices
    ``reset`` accepts) and ``duration_s`` (how long a scene lasts; ``math.inf`` if unbounded).
    """

    geometry: SceneGeometry
    frame_hz: int
    n_cavs: int
    scenes: int
    duration_s: float = math.inf

    def check_index(self, scene_index: int) -> int:
        """``scene_index`` as an int in [0, scenes); else ConfigError naming ``scene_index``.

        Live and recorded scenes behave alike: an index past the last scene is an error, never
        silently wrapped.
        """
        ok = isinstance(scene_index, int | np.integer) and not isinstance(scene_index, bool)
        if not ok or not 0 <= scene_index < self.scenes:
            raise ConfigError(
                "scene_index", f"must be an integer in [0, {self.scenes}), got {scene_index!r}"
            )
        return int(scene_index)

    @abstractmethod
    def reset(self, scene_index: int) -> FrameTable:
        """Start scene ``scene_index``; returns its frame at time 0."""

    @abstractmethod
    def advance(self, frames: int) -> FrameTable:
        """The next ``frames`` truth frames (times after each)."""

    def road(self):
        """A highway-env ``Road`` whose lanes the renderer draws, or None for no lanes."""
        return None

    def close(self) -> None:
        """Release what the scene holds (simulators, files); nothing by default."""
        return None


#: builds a scene from the validated configuration; ``bank()`` returns the environment's scene
#: bank (recording the default bank on first call), for kinds that replay one.
SceneFactory = Callable[["ScenarioConfig", Callable[[], "SceneBank"]], Scene]
#: scene kinds by name (conclave_env/registry.py; other packages' kinds through the
#: ``conclave_env.scenes`` entry-point group)
SCENES: Registry[SceneFactory] = Registry("scene", SCENE_GROUP, "scene")


def register_scene(name: str) -> Callable[[SceneFactory], SceneFactory]:
    """Decorator: make ``factory`` available as ``parallel_env(scene=name)``.

    Re-importing its module replaces the factory (harmless); another factory under a taken name
    is a ConfigError.
    """
    return SCENES.decorator(name)


def make_scene(name: str, config: ScenarioConfig, bank: Callable[[], SceneBank]) -> Scene:
    """The registered scene ``name``; ConfigError naming ``scene`` if none is registered."""
    return SCENES.lookup(name)(config, bank)
