"""Ground truth: the scene interface and its registered kinds ("live", "bank")."""

from conclave_env.scene import bank, intersection  # noqa: F401 - registers the built-in kinds
from conclave_env.scene.base import SCENES, Scene, SceneGeometry, make_scene, register_scene

__all__ = ["SCENES", "Scene", "SceneGeometry", "make_scene", "register_scene"]
