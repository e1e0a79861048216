"""The scene a camera sees: profiles (``plain``, ``realistic``, or a TOML file) of the road surface, paint,
roadside objects, light, traffic looks and camera effects, drawn per work unit and per frame from seeded
streams (docs/formats.md "Scene profiles"). Heavy modules (PyBullet, OpenCV, trimesh) load lazily."""
from __future__ import annotations

from bulletdrive.scene.profile import PRESETS, SCENE_NAMES, SceneProfile, load_scene

__all__ = ["PRESETS", "SCENE_NAMES", "SceneProfile", "load_scene"]
