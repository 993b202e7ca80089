"""The renderer refuses what it cannot render, and its depth stays in ``[0, max_depth]`` everywhere else.

A camera outside the floor-to-ceiling slab saw the planes from behind: depth came out negative
(-138 m at y = 10), outside the sensor's range, without an error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tinav.errors import InputError
from tinav.render import Renderer
from tinav.scene import generate_scene

SCENE = generate_scene(7)
R = Renderer(24, 18)


@pytest.mark.parametrize(
    "kwargs,field",
    [
        ({"sensor_height": float("nan")}, "sensor_height"),
        ({"sensor_height": -1.0}, "sensor_height"),
        ({"sensor_height": 0.0}, "sensor_height"),
        ({"max_depth": float("nan")}, "max_depth"),
        ({"max_depth": float("inf")}, "max_depth"),
        ({"max_depth": 0.0}, "max_depth"),
        ({"hfov": float("nan")}, "hfov"),
        ({"hfov": 180.0}, "hfov"),
        ({"width": 32.5}, "width"),
        ({"height": 0}, "height"),
        ({"width": True}, "width"),
    ],
)
def test_bad_camera_options_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(InputError, match=field):
        Renderer(**{"width": 16, "height": 16, **kwargs})


@pytest.mark.parametrize("y,sensor_height", [(10.0, 1.25), (0.0, 5.0), (-1.3, 1.25), (-1.25, 1.25), (SCENE.ceiling_height - 1.25, 1.25)])
def test_a_camera_outside_floor_and_ceiling_is_refused(y, sensor_height):
    r = Renderer(16, 16, sensor_height=sensor_height)
    with pytest.raises(InputError, match="between the floor"):
        r.render(SCENE, [[2.0, y, 3.0]], [0.0])


def test_one_bad_view_in_a_batch_is_named():
    with pytest.raises(InputError, match="view 1"):
        R.render(SCENE, [[2.0, 0.0, 3.0], [2.0, 3.0, 3.0]], [0.0, 0.0])


def _free_point(u: float, v: float) -> tuple[float, float]:
    free = np.argwhere(SCENE.navigability().free)
    i, j = free[int(u * (len(free) - 1))]
    grid = SCENE.navigability()
    return grid.origin[0] + (j + 0.5) * grid.resolution, grid.origin[1] + (i + v) * grid.resolution


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    u=st.floats(0, 1),
    v=st.floats(0.01, 0.99),
    lift=st.floats(1e-3, 1 - 1e-3),
    heading=st.floats(-math.pi, math.pi),
    max_depth=st.sampled_from([0.5, 3.0, 10.0, 40.0]),
)
def test_depth_is_in_range_for_any_valid_camera(u, v, lift, heading, max_depth):
    # A camera anywhere between floor and ceiling, over free floor: y = lift * ceiling - sensor_height.
    x, z = _free_point(u, v)
    r = Renderer(24, 18, max_depth=max_depth)
    y = lift * SCENE.ceiling_height - r.sensor_height
    d = r.render(SCENE, [[x, y, z]], [heading])["depth"]
    assert np.all(np.isfinite(d)) and d.min() >= 0.0 and d.max() <= np.float32(max_depth), (d.min(), d.max())


@pytest.mark.parametrize("camera", ["floor", "ceiling"])
def test_depth_is_in_range_at_the_limits(camera):
    # A millimetre above the floor or below the ceiling: half the rays hit that plane almost at once.
    r = Renderer(24, 18)
    x, z = _free_point(0.5, 0.5)
    h = 1e-3 if camera == "floor" else SCENE.ceiling_height - 1e-3
    d = r.render(SCENE, [[x, h - r.sensor_height, z]] * 6, np.linspace(-3, 3, 6))["depth"]
    assert np.all(np.isfinite(d)) and d.min() >= 0.0 and d.max() <= r.max_depth
    rows = d[:, -1, :] if camera == "floor" else d[:, 0, :]  # the bottom row sees the floor, the top row the ceiling
    assert rows.max() < 0.01, f"the nearest plane should be within 1 cm, got {rows.max()}"


def test_out_arrays_are_filled_in_place_or_replaced():
    """The kernel writes flat views of its outputs: an ``out`` array it cannot view flat is replaced, never half-filled."""
    pos, head = [[2.0, 0.0, 3.0], [3.0, 0.0, 2.0]], [0.3, -1.2]
    fresh = R.render(SCENE, pos, head)
    reusable = {k: np.zeros_like(v) for k, v in fresh.items()}
    filled = R.render(SCENE, pos, head, out=reusable)
    for key, value in fresh.items():
        assert filled[key] is reusable[key]
        np.testing.assert_array_equal(filled[key], value)
    wide = {k: np.zeros((2, R.height, 2 * R.width) + v.shape[3:], v.dtype) for k, v in fresh.items()}
    strided = {k: v[:, :, ::2] for k, v in wide.items()}  # the right shape and dtype, not C-contiguous
    wrong_dtype = {k: np.zeros(v.shape, np.float64) for k, v in fresh.items()}
    for out in (strided, wrong_dtype):
        got = R.render(SCENE, pos, head, out=out)
        for key, value in fresh.items():
            assert got[key] is not out[key]
            np.testing.assert_array_equal(got[key], value)
    assert not any(v.any() for v in wide.values())
