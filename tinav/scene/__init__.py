"""Procedural houses: :func:`generate_scene` and the :class:`Scene` it returns; buildings of several floors: :func:`generate_building`."""

from tinav.scene.building import check_building, generate_building
from tinav.scene.categories import CATEGORY_NAMES, NUM_CATEGORIES, ROOM_TYPES
from tinav.scene.generate import SceneInvariantError, SceneOptions, check_invariants, generate_scene
from tinav.scene.levels import Level, Staircase
from tinav.scene.scene import AGENT_HEIGHT, AGENT_RADIUS, Box, Doorway, NavGrid, Room, Scene, SceneFormatError, SceneObject

__all__ = [
    "AGENT_HEIGHT",
    "AGENT_RADIUS",
    "CATEGORY_NAMES",
    "NUM_CATEGORIES",
    "ROOM_TYPES",
    "Box",
    "Doorway",
    "Level",
    "NavGrid",
    "Room",
    "Scene",
    "SceneFormatError",
    "SceneInvariantError",
    "SceneObject",
    "SceneOptions",
    "Staircase",
    "check_building",
    "check_invariants",
    "generate_building",
    "generate_scene",
]
