"""Gymnasium environments of tinav: ``tinav/VLNCE-v0`` and ``tinav/VLNCE-Waypoint-v0``.

Importing ``tinav.envs`` is the one way the ids get registered (``import tinav`` alone does not):
every module that makes an env imports it. Each id has a native batched ``vector_entry_point``::

    import tinav.envs
    env = gymnasium.make("tinav/VLNCE-v0", data=Path("DATA"), split="val_unseen")
    venv = tinav.envs.make_vec("tinav/VLNCE-v0", 8, data=Path("DATA"), split="train")  # the native vector env

Episodes built in memory are passed as ``episodes=[...]`` with ``scenes=SceneStore(...)`` holding
their houses; without one, an id ``house_<seed>`` is regenerated with the default house options.
"""

import gymnasium as gym

from tinav.actions import ACTION_NAMES, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from tinav.envs.core import VLNCEConfig
from tinav.envs.view import Privileged, Sensors
from tinav.envs.waypoint import MAX_DECISIONS

ENV_IDS = ("tinav/VLNCE-v0", "tinav/VLNCE-Waypoint-v0")


def register() -> None:
    """Register the tinav ids with gymnasium (idempotent)."""
    if "tinav/VLNCE-v0" not in gym.registry:
        gym.register(
            id="tinav/VLNCE-v0",
            entry_point="tinav.envs.vlnce:VLNCEEnv",
            vector_entry_point="tinav.envs.vlnce:VLNCEVectorEnv",
            max_episode_steps=VLNCEConfig.max_steps,  # the env's own cap (500); a larger max_steps needs a larger one
            disable_env_checker=True,
        )
    if "tinav/VLNCE-Waypoint-v0" not in gym.registry:
        gym.register(
            id="tinav/VLNCE-Waypoint-v0",
            entry_point="tinav.envs.waypoint:WaypointEnv",
            vector_entry_point="tinav.envs.waypoint:WaypointVectorEnv",
            max_episode_steps=MAX_DECISIONS,
            disable_env_checker=True,
        )


def make_vec(env_id: str, num_envs: int, **kwargs) -> gym.vector.VectorEnv:
    """The native batched env of ``env_id`` (its ``vector_entry_point``) with ``num_envs`` rows; ``kwargs`` configure it."""
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)


register()

__all__ = [
    "ACTION_NAMES",
    "ENV_IDS",
    "MOVE_FORWARD",
    "Privileged",
    "STOP",
    "TURN_LEFT",
    "TURN_RIGHT",
    "Sensors",
    "VLNCEConfig",
    "make_vec",
    "register",
]
