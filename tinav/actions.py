"""VLN-CE's action space, in one place: the action ids, the step and turn sizes, and the angle wrap.

The simulator (``tinav.sim``), the follower (``tinav.nav``), the envs, the data generator and the
agents all read these, so a change of step size is one edit. Headings follow Habitat: radians
about +y, 0 looking along -z, positive turning left.
"""

from __future__ import annotations

import math

import numpy as np

STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2, 3
ACTION_NAMES = ("STOP", "MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT")
NUM_ACTIONS = len(ACTION_NAMES)
FORWARD_STEP = 0.25
"""Metres of one MOVE_FORWARD (VLN-CE's)."""
TURN_ANGLE = math.radians(15.0)
"""Radians of one TURN_LEFT / TURN_RIGHT (VLN-CE's)."""


def wrap_angle(angle: float) -> float:
    """Wrap one angle to ``(-pi, pi]``."""
    return math.atan2(math.sin(angle), math.cos(angle))


def wrap_angles(angles: np.ndarray) -> np.ndarray:
    """Wrap radians to ``(-pi, pi]``, element by element.

    Scalar ``math`` keeps every row's result independent of the batch it is in: numpy's SIMD
    transcendental loops can differ in the last bit between a vector lane and the scalar tail.
    """
    return np.array([wrap_angle(a) for a in np.asarray(angles, dtype=np.float64).ravel()]).reshape(np.shape(angles))
