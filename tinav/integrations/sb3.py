"""Stable-Baselines3 on tinav: a features extractor and an adapter of the native vector env to SB3's ``VecEnv``.

The extractor reads every observation, the instruction tokens included. Needs ``pip install "tinav[sb3]"``.

::

    import tinav.envs
    from stable_baselines3 import PPO
    from tinav.integrations.sb3 import TinavExtractor, VecEnvAdapter

    venv = VecEnvAdapter(tinav.envs.make_vec("tinav/VLNCE-v0", 8, data=Path("DATA"), split="train"))
    model = PPO("MultiInputPolicy", venv, policy_kwargs={"features_extractor_class": TinavExtractor})
    model.learn(10_000)

SB3's own extractor would feed the 200 instruction token ids in as floats and flatten the depth image;
:class:`TinavExtractor` embeds the tokens (mean over the non-padding ones), runs a small CNN over each image
sensor (``rgb``, ``depth``; ``semantic`` ids are left out) and passes the rest (``heading``, ``compass``)
through. The single envs work with SB3 as they are (``check_env`` passes); the waypoint env's ``Dict``
action space is one SB3's algorithms do not take.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space_channels_first
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv

from tinav.envs.base import EpisodeVectorEnv
from tinav.errors import InputError

IMAGE_KEYS = ("rgb", "depth")


class TinavExtractor(BaseFeaturesExtractor):
    """Features of a tinav observation dict: token embeddings, a small CNN per image sensor, the low-dim sensors.

    Args:
        observation_space: the env's ``Dict`` observation space.
        token_dim: size of a token embedding.
        image_dim: features per image sensor.
    """

    def __init__(self, observation_space: spaces.Dict, token_dim: int = 64, image_dim: int = 128):
        sizes, nets, first = {}, {}, {}
        for key, space in observation_space.spaces.items():
            if key == "instruction":
                nets[key] = torch.nn.Embedding(int(space.high.max()) + 1, token_dim, padding_idx=0)
                sizes[key] = token_dim
            elif key in IMAGE_KEYS:
                # SB3 moves a uint8 image's channels first (VecTransposeImage) and scales it to [0, 1] itself.
                first[key] = is_image_space_channels_first(space) if space.dtype == np.uint8 else False
                channels = space.shape[-3] if first[key] else space.shape[-1]
                nets[key] = torch.nn.Sequential(
                    torch.nn.Conv2d(channels, 16, 5, stride=4),
                    torch.nn.ReLU(),
                    torch.nn.Conv2d(16, 32, 3, stride=2),
                    torch.nn.ReLU(),
                    torch.nn.AdaptiveAvgPool2d(2),
                    torch.nn.Flatten(),
                    torch.nn.Linear(128, image_dim),
                    torch.nn.ReLU(),
                )
                sizes[key] = image_dim * int(np.prod(space.shape[:-3]))  # a panorama's views side by side
            elif key != "semantic":
                sizes[key] = int(np.prod(space.shape))
        super().__init__(observation_space, features_dim=sum(sizes.values()))
        self.keys = list(sizes)
        self.nets = torch.nn.ModuleDict(nets)
        self.channels_first = first

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        out = []
        for key in self.keys:
            x = obs[key]
            if key == "instruction":
                tokens = x.long()
                keep = (tokens > 0).float().unsqueeze(-1)
                out.append((self.nets[key](tokens) * keep).sum(1) / keep.sum(1).clamp(min=1.0))
            elif key in IMAGE_KEYS:
                images = x.reshape(-1, *x.shape[-3:]).float()
                if not self.channels_first[key]:
                    images = images.permute(0, 3, 1, 2)
                out.append(self.nets[key](images).reshape(x.shape[0], -1))
            else:
                out.append(x.reshape(x.shape[0], -1).float())
        return torch.cat(out, dim=1)


class VecEnvAdapter(VecEnv):
    """SB3's ``VecEnv`` over tinav's native vector env (``tinav.envs.make_vec``), one batched core for all rows.

    An episode that ends starts the next one in the same step, as SB3 expects: the last observation is in
    ``infos[i]["terminal_observation"]`` and a step-limit end sets ``infos[i]["TimeLimit.truncated"]``.
    """

    def __init__(self, env: gym.vector.VectorEnv):
        if not isinstance(env, EpisodeVectorEnv):
            raise InputError(f"VecEnvAdapter: expected tinav's native vector env (tinav.envs.make_vec), got {type(env).__name__}")
        env.autoreset_mode = gym.vector.AutoresetMode.SAME_STEP
        env.metadata = {**env.metadata, "autoreset_mode": env.autoreset_mode}
        self.env = env
        self._actions: np.ndarray | None = None
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self):
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        obs, _ = self.env.reset(seed=seed, options=self._options[0] or None)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.env.step(self._actions)
        infos = [_row(info, i) for i in range(self.num_envs)]
        for i in np.flatnonzero(terminated | truncated):
            final = infos[i].pop("final_info", {})
            infos[i] = {**final, "terminal_observation": infos[i].pop("final_obs")}
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards.astype(np.float32), terminated | truncated, infos

    def close(self) -> None:
        self.env.close()

    def _rows(self, indices) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        values = self.env.get_attr(attr_name)
        return [values[i] for i in self._rows(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        self.env.set_attr(attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        values = self.env.call(method_name, *method_args, **method_kwargs)
        return [values[i] for i in self._rows(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._rows(indices)]


def _row(info: dict, i: int) -> dict:
    """Row ``i`` of a gymnasium vector info dict (the rows a ``_key`` mask leaves out are left out)."""
    out = {}
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info.get(f"_{key}")
        if mask is not None and not mask[i]:
            continue
        out[key] = _row(value, i) if isinstance(value, dict) else value[i]
    return out
