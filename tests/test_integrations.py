"""tinav's envs in Stable-Baselines3 and TorchRL (issue 41); skipped where the optional extras are not installed."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import tinav.envs


def test_sb3_check_env_passes_on_both_envs(tiny_dataset):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    for env_id in tinav.envs.ENV_IDS:
        env = gym.make(env_id, data=tiny_dataset, split="train", width=32, height=32)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # SB3's advice on image sizes and Dict actions
            check_env(env.unwrapped)  # raises on a contract broken (it did on numpy bools)


def test_the_sb3_adapter_starts_the_next_episode_in_the_step_that_ends_one(tiny_dataset):
    pytest.importorskip("stable_baselines3")
    from tinav.integrations.sb3 import VecEnvAdapter

    venv = VecEnvAdapter(tinav.envs.make_vec("tinav/VLNCE-v0", 2, data=tiny_dataset, split="train", width=16, height=16, max_steps=3))
    first = venv.reset()
    for _ in range(3):
        obs, rewards, dones, infos = venv.step(np.array([2, 3]))  # turns only: the step limit ends both
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)
    assert all(set(i["terminal_observation"]) == set(first) and "ndtw" in i for i in infos)
    assert [i["steps_taken"] for i in infos] == [3, 3]
    np.testing.assert_array_equal(obs["instruction"].shape, first["instruction"].shape)
    _, _, dones, _ = venv.step(np.array([2, 3]))
    assert not dones.any()  # a fresh episode, not the NEXT_STEP reset step


def test_a_few_hundred_ppo_steps_with_the_instruction_extractor(tiny_dataset):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from tinav.integrations.sb3 import TinavExtractor, VecEnvAdapter

    venv = VecEnvAdapter(tinav.envs.make_vec("tinav/VLNCE-v0", 2, data=tiny_dataset, split="train", width=32, height=32, max_steps=40))
    model = PPO(
        "MultiInputPolicy",
        venv,
        n_steps=64,
        batch_size=32,
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs={"features_extractor_class": TinavExtractor},
    )
    model.learn(256)
    assert model.num_timesteps >= 256
    assert isinstance(model.policy.features_extractor.nets["instruction"], __import__("torch").nn.Embedding)


def test_torchrl_gym_env_passes_its_spec_check_and_reads_numpy_info(tiny_dataset):
    pytest.importorskip("torchrl")
    from torchrl.envs import GymEnv, SerialEnv
    from torchrl.envs.libs.gym import default_info_dict_reader
    from torchrl.envs.utils import check_env_specs

    def make():
        return GymEnv("tinav/VLNCE-v0", data=tiny_dataset, split="train", width=32, height=32)  # its frameskip try is refused

    env = make()
    check_env_specs(env)
    env.set_info_dict_reader(default_info_dict_reader(["distance_to_goal", "collided", "steps_taken"]))
    steps = env.rollout(5)["next", "steps_taken"].flatten().tolist()  # a random STOP may end it early
    assert steps[:-1] == list(range(1, len(steps))) and steps[-1] in (len(steps) - 1, len(steps))  # STOP is not a step taken
    batched = SerialEnv(2, make)
    assert batched.rollout(4, break_when_any_done=False)["next", "reward"].shape[:2] == (2, 4)


def test_torchrl_gym_wrapper_runs_over_the_native_vector_env(tiny_dataset):
    """gymnasium's ``autoreset_mode="disabled"``, the mode TorchRL prefers: TorchRL resets each ended row in place."""
    pytest.importorskip("torchrl")
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    venv = tinav.envs.make_vec(
        "tinav/VLNCE-v0", 2, data=tiny_dataset, split="train", width=16, height=16, autoreset_mode="disabled", max_steps=5
    )
    env = GymWrapper(venv)
    check_env_specs(env)
    td = env.rollout(12, break_when_any_done=False)
    assert tuple(td.batch_size) == (2, 12)
    assert int(td["next", "done"].sum()) >= 4  # episodes of at most 5 steps: every row ended and went on at least twice


def test_torchrl_gym_env_takes_the_waypoint_env_s_dict_actions(tiny_dataset):
    pytest.importorskip("torchrl")
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv("tinav/VLNCE-Waypoint-v0", data=tiny_dataset, split="train", width=16, height=16)
    check_env_specs(env)  # its Box actions arrive as one-element arrays
    assert env.rollout(4)["next", "reward"].shape[-1] == 1
