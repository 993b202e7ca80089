"""Bad configs, episodes and actions are refused up front, with one line naming the field.

Each test here failed before the check it covers existed (see the robustness issue): the env
accepted the value and misbehaved later, or said something wrong.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from tinav.data import Episode, SceneStore, check_episodes, read_split
from tinav.envs import make_vec
from tinav.errors import InputError

SMALL = {"width": 16, "height": 16}


def _episode(ep: Episode, **changes) -> Episode:
    return Episode(**{**ep.__dict__, "episode_id": 999, **changes})


@pytest.mark.parametrize(
    "option,value",
    [
        ("max_steps", 0),
        ("max_steps", -3),
        ("forward_step", -0.25),
        ("forward_step", float("nan")),
        ("success_distance", -1.0),
        ("success_distance", 0.0),
        ("instruction_length", 0),
        ("sensor_height", float("nan")),
        ("max_depth", float("nan")),
        ("max_depth", -2.0),
        ("width", 16.5),
        ("turn_angle", 0.0),
        ("agent_radius", -0.1),
        ("rgb", "yes"),
    ],
)
def test_bad_config_values_are_refused_naming_the_field(option, value, episodes, store):
    with pytest.raises(InputError, match=option):
        gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, **{**SMALL, option: value})


def test_a_fractional_episode_index_is_refused(episodes, store):
    env = gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, **SMALL).unwrapped
    with pytest.raises(InputError, match="episode_index.*integer.*1.7"):
        env.reset(options={"episode_index": 1.7})
    assert env.reset(options={"episode_index": np.int64(1)})[1]["episode_id"] == episodes[1].episode_id


def test_a_string_seed_of_the_vector_env_is_named_as_such(episodes, store):
    venv = make_vec("tinav/VLNCE-v0", 2, episodes=episodes, scenes=store, **SMALL)
    with pytest.raises(InputError, match="seed must be None, an integer or a list of 2 integers, got 'x'"):
        venv.reset(seed="x")


def test_the_waypoint_vector_env_refuses_too_many_actions(episodes, store):
    venv = make_vec("tinav/VLNCE-Waypoint-v0", 2, episodes=episodes, scenes=store, **SMALL)
    venv.reset(seed=0)
    three = {"stop": np.zeros(3, dtype=np.int64), "heading": np.zeros(3), "distance": np.full(3, 0.5)}
    with pytest.raises(InputError, match="2-long arrays"):
        venv.step(three)
    two = {k: v[:2] for k, v in three.items()}
    assert venv.step(two)[1].shape == (2,)


# ---------------------------------------------------------------------------------------------
# Episodes are checked against their house when the env loads them
# ---------------------------------------------------------------------------------------------
def _inside_furniture(scene) -> list[float]:
    """The centre of the largest obstacle: farther than the 0.3 m snap from any free cell."""
    obj = max((o for o in scene.objects if o.box.is_obstacle() and o.category != "door"), key=lambda o: o.box.hx * o.box.hz)
    return [obj.box.cx, 0.0, obj.box.cz]


def test_a_goal_inside_furniture_is_refused_at_load(episodes, store):
    ep = episodes[0]
    bad = _episode(ep, goal_position=np.array(_inside_furniture(store.get(ep.scene_id))))
    with pytest.raises(InputError, match=r"episode 999 .*goals\[0\]\.position.*cannot be reached"):
        gym.make("tinav/VLNCE-v0", episodes=[*episodes, bad], scenes=store, **SMALL)


def test_a_start_high_above_the_floor_is_refused_at_load(episodes, store):
    ep = episodes[0]
    bad = _episode(ep, start_position=ep.start_position + [0.0, 50.0, 0.0])
    with pytest.raises(InputError, match="episode 999 .*start_position.*not on the floor"):
        gym.make("tinav/VLNCE-v0", episodes=[bad], scenes=store, **SMALL)


def test_a_goal_outside_the_house_is_refused_at_load(episodes, store):
    bad = _episode(episodes[2], goal_position=np.array([-3.0, 0.0, 1.0]))
    with pytest.raises(InputError, match="episode 999 .*goals.*outside the house"):
        make_vec("tinav/VLNCE-v0", 2, episodes=[*episodes, bad], scenes=store, **SMALL)


def test_a_goal_in_a_closed_pocket_is_refused(houses):
    # A pocket of free floor walled off from the start: free, but in another component.
    from tinav.scene import Box, Scene

    # A wall at x = 2 splits the house; one at z = 2 splits its right half again.
    walls = [Box(2.0, 2.0, 0.05, 2.0, 0.0, 0.0, 2.9), Box(3.0, 2.0, 1.0, 0.05, 0.0, 0.0, 2.9)]
    scene = Scene(
        seed=424242,
        width=4.0,
        depth=4.0,
        ceiling_height=2.9,
        rooms=houses[0].rooms[:1],
        doorways=[],
        walls=walls,
        wall_rooms=[0, 0],
        objects=[],
    )
    store = SceneStore()
    store.add(scene)
    ep = Episode(1, 1, scene.scene_id, np.array([1.0, 0.0, 1.0]), [0.0, 0.0, 0.0, 1.0], "go", [1], np.array([3.0, 0.0, 1.0]))
    with pytest.raises(InputError, match="episode 1 .*cannot be reached"):
        check_episodes([ep], store, "hand-built")
    ok = Episode(2, 2, scene.scene_id, np.array([1.0, 0.0, 1.0]), [0.0, 0.0, 0.0, 1.0], "go", [1], np.array([1.0, 0.0, 3.0]))
    check_episodes([ok], store, "hand-built")


def test_every_generated_episode_passes_the_load_check(tiny_dataset):
    for split in ("train", "val_seen", "val_unseen", "test"):
        episodes, _ = read_split(tiny_dataset, split)
        check_episodes(episodes, SceneStore(tiny_dataset / "scenes"), split)
