"""``env.privileged()``: a read-only snapshot of the env rows, equal to the core it was taken from."""

import dataclasses

import numpy as np
import pytest

import tinav.envs
from tinav.envs import Privileged


def _env(episodes, store, n):
    return tinav.envs.make_vec("tinav/VLNCE-v0", n, episodes=episodes, scenes=store, width=16, height=16)


def test_the_view_is_the_core_as_it_stood(episodes, store):
    env = _env(episodes, store, 3)
    env.reset(seed=0)
    env.step(np.array([1, 2, 1]))
    view, core = env.privileged(), env.core
    assert isinstance(view, Privileged)
    np.testing.assert_array_equal(view.position, core.position)
    np.testing.assert_array_equal(view.heading, core.heading)
    np.testing.assert_array_equal(view.steps, core.steps)
    np.testing.assert_array_equal(view.distance, core.distance)
    assert all(a is b for a, b in zip(view.scene, core.scene, strict=True))
    assert all(a is b for a, b in zip(view.episode, core.episode, strict=True))
    assert all(a is b for a, b in zip(view.field, core.fields, strict=True))
    assert [len(p) for p in view.path] == [len(p) for p in core.path] == [2, 2, 2]
    assert view.sensors.max_depth == env.cfg.max_depth and view.sensors.hfov == env.cfg.hfov
    # A snapshot: the env moves on, the view does not.
    before = view.position.copy()
    env.step(np.array([1, 1, 1]))
    np.testing.assert_array_equal(view.position, before)
    assert not np.array_equal(env.privileged().position, before)


def test_the_view_cannot_write_back(episodes, store):
    env = _env(episodes, store, 2)
    env.reset(seed=0)
    view = env.privileged()
    with pytest.raises(ValueError, match="read-only"):
        view.position[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        view.distance[:] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        view.heading = np.zeros(2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        view.sensors.max_depth = 1.0
    assert isinstance(view.scene, tuple) and isinstance(view.path[0], tuple)


def test_first_contact_is_the_collision_kernels(episodes, store):
    env = _env(episodes, store, 2)
    env.reset(seed=0)
    view, collider = env.privileged(), env.core.mover.collider
    rows = np.array([0, 0, 1, 1])
    starts = view.position[rows][:, [0, 2]]
    moves = np.array([[20.0, 0.0], [0.0, 0.1], [-20.0, 0.0], [0.0, -20.0]])  # 20 m always hits a wall
    toi = view.first_contact(rows, starts, moves)
    _, expected = collider.query(np.array([collider.slot(view.scene[r]) for r in rows], dtype=np.int32), starts, moves)
    np.testing.assert_array_equal(toi, expected)
    assert np.all(toi[[0, 2, 3]] < 1.0) and np.all((toi >= 0.0) & (toi <= 1.0))
