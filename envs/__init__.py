"""Gymnasium environments of tinav: ``tinav/VLNCE-v0`` and ``tinav/VLNCE-Waypoint-v0``.

Importing ``tinav`` registers both ids; each has a native batched ``vector_entry_point``::

    env = gymnasium.make("tinav/VLNCE-v0", data=Path("DATA"), split="val_unseen")
    venv = gymnasium.make_vec("tinav/VLNCE-v0", num_envs=8, vectorization_mode="vector_entry_point", data=Path("DATA"), split="train")

Episodes built in memory are passed as ``episodes=[...]`` with ``scenes=SceneStore(...)`` holding
their houses; without one, an id ``house_<seed>`` is regenerated with the default house options.
"""

import gymnasium as gym

from tinav.envs.core import ACTION_NAMES, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, VLNCEConfig

ENV_IDS = ("tinav/VLNCE-v0", "tinav/VLNCE-Waypoint-v0")


def register() -> None:
    """Register the tinav ids with gymnasium (idempotent)."""
    if "tinav/VLNCE-v0" not in gym.registry:
        gym.register(
            id="tinav/VLNCE-v0",
            entry_point="tinav.envs.vlnce:VLNCEEnv",
            vector_entry_point="tinav.envs.vlnce:VLNCEVectorEnv",
            disable_env_checker=True,
        )
    if "tinav/VLNCE-Waypoint-v0" not in gym.registry:
        gym.register(
            id="tinav/VLNCE-Waypoint-v0",
            entry_point="tinav.envs.waypoint:WaypointEnv",
            vector_entry_point="tinav.envs.waypoint:WaypointVectorEnv",
            disable_env_checker=True,
        )


register()

__all__ = ["ACTION_NAMES", "ENV_IDS", "MOVE_FORWARD", "STOP", "TURN_LEFT", "TURN_RIGHT", "VLNCEConfig", "register"]
