"""What agents and experts may read of the simulator beyond the observations: a typed, read-only view.

In the spirit of Habitat's privileged sensors and measures (``PointGoalSensor``, VLN-CE's
``VLNOracleActionSensor``): the env owns its state, and ``env.privileged()`` hands out a frozen
snapshot of what a teacher, an analysis or the demo needs of it, per row: the pose, the house, the
episode, the goal's distance field and geodesic distance, the path so far, the sensor settings,
and the collision geometry as a query. Nothing in it writes back to the env, and
:class:`~tinav.envs.core.BatchCore`'s fields stay the env's own business, so a wrapper can sit
between an agent and its env.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tinav.data import Episode
from tinav.nav import DistanceField
from tinav.scene import Scene
from tinav.sim import Collider


@dataclass(frozen=True)
class Sensors:
    """The camera and success settings of the env (the names of ``VLNCEConfig``'s fields)."""

    hfov: float
    sensor_height: float
    max_depth: float
    normalize_depth: bool
    agent_radius: float
    success_distance: float


@dataclass(frozen=True)
class Privileged:
    """A read-only snapshot of N env rows, taken when ``env.privileged()`` is called.

    The arrays are copies that cannot be written; the houses, episodes and distance fields are
    the env's own objects (identity is kept, so ``view.scene[r] is`` the row's house until it resets).
    """

    sensors: Sensors
    position: np.ndarray
    """``(N, 3)`` agent positions (m, y up)."""
    heading: np.ndarray
    """``(N,)`` headings (rad; 0 faces -z, counter-clockwise positive)."""
    steps: np.ndarray
    """``(N,)`` moves and turns taken this episode."""
    distance: np.ndarray
    """``(N,)`` geodesic distance to the goal (m; NaN without a goal)."""
    scene: tuple[Scene | None, ...]
    episode: tuple[Episode | None, ...]
    field: tuple[DistanceField | None, ...]
    """The goal's geodesic distance field of each row (``None`` without a goal)."""
    path: tuple[tuple[np.ndarray, ...], ...]
    """Every position of each row's episode so far, the start first."""
    _collider: Collider

    def first_contact(self, rows: np.ndarray, starts: np.ndarray, moves: np.ndarray) -> np.ndarray:
        """How far each straight move goes before the agent's disc first touches its row's house; one collision launch.

        Args:
            rows: ``(M,)`` the env row of each move.
            starts: ``(M, 2)`` start points (x, z).
            moves: ``(M, 2)`` displacements (x, z).

        Returns:
            ``(M,)`` the fraction in ``[0, 1]`` of each move before the first contact (1: none).
        """
        slots = np.array([self._collider.slot(self.scene[r]) for r in rows], dtype=np.int32)
        # In a building what the disc meets depends on the floor: each row's feet (a house's obstacles are unbounded).
        feet = np.array([self.position[r][1] for r in rows]) if any(self.scene[r].multifloor for r in rows) else None
        _, toi = self._collider.query(slots, starts, moves, heights=feet)
        return toi


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.flags.writeable = False
    return a


def view_of(core) -> Privileged:
    """The view of a :class:`~tinav.envs.core.BatchCore`'s rows as they stand now."""
    c = core.cfg
    return Privileged(
        sensors=Sensors(c.hfov, c.sensor_height, c.max_depth, c.normalize_depth, c.agent_radius, c.success_distance),
        position=_frozen(core.position),
        heading=_frozen(core.heading),
        steps=_frozen(core.steps),
        distance=_frozen(core.distance),
        scene=tuple(core.scene),
        episode=tuple(core.episode),
        field=tuple(core.fields),
        path=tuple(tuple(p) for p in core.path),
        _collider=core.mover.collider,
    )
