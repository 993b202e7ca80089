"""tinav's envs as gymnasium's wrappers and the RL libraries expect them (issue 41): Habitat's measures on every
step, Python bools, the vector env's attribute interface, Python's wording for an unknown option, and a one-line
refusal of fork-based async workers."""

import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit

import tinav.envs
from tinav.errors import InputError

MEASURES = ("success", "spl", "ndtw", "path_length", "steps_taken", "collisions", "distance_to_goal", "instruction_text")


@pytest.mark.parametrize("env_id", tinav.envs.ENV_IDS)
def test_an_outer_time_limit_ends_with_every_measure_in_info(env_id, tiny_dataset):
    env = TimeLimit(gym.make(env_id, data=tiny_dataset, split="val_unseen", width=32, height=32), 5)
    obs, info = env.reset(seed=0)
    assert set(MEASURES) <= info.keys() and info["steps_taken"] == 0
    action = 1 if env_id == "tinav/VLNCE-v0" else {"stop": 0, "heading": np.float32(0.5), "distance": np.float32(0.25)}
    for step in range(1, 6):
        obs, reward, terminated, truncated, info = env.step(2 if env_id == "tinav/VLNCE-v0" and step % 2 else action)
        assert type(terminated) is bool and type(truncated) is bool  # SB3's check_env wants Python bools
        assert set(MEASURES) <= info.keys(), sorted(info)
        if terminated:
            break
    assert truncated or terminated
    assert info["steps_taken"] == step and info["path_length"] == info["trajectory_length"]
    assert info["success"] == 0.0 and 0.0 <= info["ndtw"] <= 1.0 and set(info["collisions"]) == {"count", "is_collision"}
    assert info["instruction_text"] == env.unwrapped.episode.instruction_text


def test_collisions_count_the_forward_moves_that_hit(episodes, store):
    env = gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, width=16, height=16)
    env.reset(seed=0)
    hits = 0
    for _ in range(60):  # straight ahead until walls stop it
        _, _, terminated, truncated, info = env.step(1)
        hits += info["collided"]
        assert info["collisions"] == {"count": hits, "is_collision": info["collided"]}
    assert hits > 0


def test_an_unknown_option_is_refused_in_python_s_own_words(episodes, store):
    # TorchRL's GymEnv retries without an option (frameskip) when the error says "unexpected keyword argument".
    with pytest.raises(TypeError, match="got an unexpected keyword argument 'frameskip'"):
        gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, frameskip=2)


def test_the_native_vector_env_answers_get_attr_call_and_set_attr(episodes, store):
    env = tinav.envs.make_vec("tinav/VLNCE-v0", 3, episodes=episodes, scenes=store, width=16, height=16)
    env.reset(seed=0)
    assert env.autoreset_mode == gym.vector.AutoresetMode.NEXT_STEP
    assert [e.episode_id for e in env.get_attr("episode")] == [e.episode_id for e in env.core.episode]
    assert env.get_attr("render_mode") == (None, None, None)
    assert env.call("render") == (None, None, None)
    env.set_attr("render_mode", "rgb_array")
    assert env.render_mode == "rgb_array"
    with pytest.raises(InputError, match="different values"):
        env.set_attr("render_mode", [None, "rgb_array", None])
    with pytest.raises(AttributeError, match="simulator state"):
        env.set_attr("position", [0, 0, 0])


def test_async_workers_forked_are_one_line_refused_in_seconds(episodes, store):
    t = time.time()
    with pytest.raises(InputError, match="'fork' start method would hang") as e:
        gym.make_vec("tinav/VLNCE-v0", num_envs=2, vectorization_mode="async", vector_kwargs={"context": "fork"}, episodes=episodes)
    assert time.time() - t < 5 and "\n" not in str(e.value)


def test_the_registered_step_limit_is_the_env_s_own_and_an_explicit_max_steps_wins(episodes, store):
    assert gym.spec("tinav/VLNCE-v0").max_episode_steps == tinav.envs.VLNCEConfig.max_steps
    assert gym.spec("tinav/VLNCE-Waypoint-v0").max_episode_steps == 20  # its decision cap
    for max_steps, ends_at in ((None, 500), (520, 520)):
        extra = {} if max_steps is None else {"max_steps": max_steps}
        env = tinav.envs.make_vec("tinav/VLNCE-v0", 1, episodes=episodes, scenes=store, width=8, height=8, **extra)
        env.reset(seed=0)
        steps, truncated = 0, [False]
        while not truncated[0] and steps < 600:
            _, _, terminated, truncated, _ = env.step(np.array([2]))  # turning in place never ends an episode
            steps += 1
        assert steps == ends_at and not terminated[0]


def test_the_oracle_action_sensor_leads_a_follower_of_it_to_the_goal(tiny_dataset):
    env = gym.make("tinav/VLNCE-v0", data=tiny_dataset, split="val_unseen", width=16, height=16, oracle_action=True)
    assert "oracle_action" in env.observation_space.spaces
    assert "oracle_action" not in gym.make("tinav/VLNCE-v0", data=tiny_dataset, split="val_unseen").observation_space.spaces
    wins = 0
    for k in range(6):
        obs, _ = env.reset(seed=0, options={"episode_index": k})
        terminated = truncated = False
        while not (terminated or truncated):
            assert env.observation_space["oracle_action"].contains(obs["oracle_action"])
            obs, _, terminated, truncated, info = env.step(int(obs["oracle_action"][0]))
        wins += terminated and info["success"] == 1.0
    assert wins == 6
    # Asked afresh each step: an agent that ignores it (turning on the spot) still gets an action toward the goal.
    obs, _ = env.reset(seed=0, options={"episode_index": 0})
    for _ in range(3):
        obs, *_ = env.step(2)
        assert obs["oracle_action"][0] in (1, 2, 3)


def test_with_autoreset_disabled_an_ended_row_waits_for_its_partial_reset(episodes, store):
    env = tinav.envs.make_vec("tinav/VLNCE-v0", 3, episodes=episodes, scenes=store, width=16, height=16, autoreset_mode="disabled")
    assert env.autoreset_mode == gym.vector.AutoresetMode.DISABLED
    obs, _ = env.reset(seed=0)
    obs, _, term, trunc, _ = env.step(np.array([1, 0, 3]))  # row 1 calls STOP
    assert term.tolist() == [False, True, False]
    with pytest.raises(InputError, match=r"rows \[1\] ended and autoreset_mode is 'disabled'"):
        env.step(np.array([1, 1, 1]))
    before = env.privileged()
    mask = np.array([False, True, False])
    fresh, info = env.reset(options={"reset_mask": mask})
    after = env.privileged()
    assert int(after.steps[1]) == 0 and after.steps[[0, 2]].tolist() == [1, 1]  # only row 1 began again
    np.testing.assert_array_equal(after.position[[0, 2]], before.position[[0, 2]])
    for k in obs:
        np.testing.assert_array_equal(fresh[k][[0, 2]], obs[k][[0, 2]])  # the others keep their last observation
    assert info["_episode_id"].tolist() == [False, True, False]
    env.step(np.array([1, 1, 1]))  # and the batch goes on
    for bad, why in (
        (np.array([1, 0, 0]), "bool numpy array of shape"),
        (np.zeros(2, bool), r"shape \(3,\)"),
        ([True, False, False], "got list"),
        (np.zeros(3, bool), "at least one row"),
    ):
        with pytest.raises(InputError, match=why):
            env.reset(options={"reset_mask": bad})
