"""``tinav/VLNCE-v0``: the low-level VLN-CE environment, single and natively vectorised.

Actions are VLN-CE's: 0 STOP, 1 MOVE_FORWARD (0.25 m), 2 TURN_LEFT (15°), 3 TURN_RIGHT (15°).
An episode terminates on STOP and is truncated after ``max_steps`` (500) steps. The reward is
the decrease of the geodesic distance to the goal, plus ``success_reward`` on a successful STOP.
``info`` carries ``position``, ``heading``, ``collided`` and ``distance_to_goal``, and at the end
of an episode the VLN-CE metrics (``trajectory_length``, ``navigation_error``, ``ndtw``,
``sdtw``, ``oracle_success``, ``success``, ``spl``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from tinav.envs.core import STOP, BatchCore, EpisodeSource, VLNCEConfig

from tinav.data import Episode, SceneStore


def observation_space(cfg: VLNCEConfig, vocab_size: int, views: int | None = None) -> spaces.Dict:
    """The observation space; ``views`` adds a leading panorama axis to the image sensors."""
    lead = () if views is None else (views,)
    h, w = cfg.height, cfg.width
    d: dict[str, spaces.Space] = {}
    if cfg.rgb:
        d["rgb"] = spaces.Box(0, 255, (*lead, h, w, 3), np.uint8)
    if cfg.depth:
        d["depth"] = spaces.Box(0.0, 1.0 if cfg.normalize_depth else cfg.max_depth, (*lead, h, w, 1), np.float32)
    if cfg.semantic:
        d["semantic"] = spaces.Box(0, np.iinfo(np.int32).max, (*lead, h, w), np.int32)
    d["instruction"] = spaces.Box(0, max(vocab_size - 1, 1), (cfg.instruction_length,), np.int64)
    if cfg.heading:
        d["heading"] = spaces.Box(-np.pi, np.pi, (1,), np.float32)
    if cfg.compass:
        d["compass"] = spaces.Box(-np.pi, np.pi, (1,), np.float32)
    return spaces.Dict(d)


def _wrap(a: float) -> float:
    return float(np.arctan2(np.sin(a), np.cos(a)))


def row_observation(core: BatchCore, row: int, sensors: dict[str, np.ndarray], k: int) -> dict[str, np.ndarray]:
    """Assemble row ``row``'s observation from entry ``k`` of batched sensor arrays."""
    obs = {name: arr[k] for name, arr in sensors.items()}
    obs["instruction"] = core.instruction(row)
    if core.cfg.heading:
        obs["heading"] = np.array([_wrap(core.heading[row])], np.float32)
    if core.cfg.compass:
        obs["compass"] = np.array([_wrap(core.heading[row] - core.start_heading[row])], np.float32)
    return obs


class VLNCEEnv(gym.Env):
    """One agent following one instruction at a time, with VLN-CE's low-level actions.

    Args:
        config: a :class:`VLNCEConfig`; keyword overrides of its fields are accepted too.
        episodes: episodes to draw from, instead of ``config.data``/``config.split``.
        scenes: where ``episodes`` find their houses (default: generated from their ids).
        render_mode: ``"rgb_array"`` returns the agent's RGB view.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        config: VLNCEConfig | None = None,
        episodes: list[Episode] | None = None,
        scenes: SceneStore | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ):
        cfg = config or VLNCEConfig()
        for k, v in overrides.items():
            if not hasattr(cfg, k):
                raise TypeError(f"VLNCEEnv: unknown option {k!r}")
            setattr(cfg, k, v)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"VLNCEEnv: render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.cfg = cfg
        self.render_mode = render_mode
        self.source = EpisodeSource(cfg, episodes, scenes)
        self.core = BatchCore(cfg, self.source, 1)
        self.observation_space = observation_space(cfg, self.source.vocab_size)
        self.action_space = spaces.Discrete(4)
        self._last_rgb: np.ndarray | None = None
        self._done = True

    @property
    def episode(self) -> Episode | None:
        """The current episode."""
        return self.core.episode[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.core.begin(0, self.source.pick(self.np_random, options))
        self._done = False
        return self._observe(), self.core.info(0)

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"VLNCEEnv.step: action {action!r} is outside Discrete(4) (0 STOP, 1 FORWARD, 2 LEFT, 3 RIGHT)")
        if self._done:
            raise RuntimeError("VLNCEEnv.step: the episode has ended; call reset()")
        core = self.core
        before = core.distance[0]
        action = int(action)
        rows = np.array([0])
        if action == STOP:
            core.collided[0] = False
            terminated = True
        else:
            core.act(rows, np.array([action]))
            terminated = False
        truncated = not terminated and core.steps[0] >= self.cfg.max_steps
        reward = 0.0 if np.isnan(before) else float(before - core.distance[0])
        info = core.info(0)
        if terminated or truncated:
            metrics = core.finish(0, called_stop=terminated)
            info.update(metrics)
            if metrics.get("success", 0.0) > 0:
                reward += self.cfg.success_reward
            self._done = True
        return self._observe(), reward, terminated, truncated, info

    def _observe(self) -> dict[str, np.ndarray]:
        sensors = self.core.sensors(np.array([0]))
        self._last_rgb = sensors.get("rgb", [None])[0]
        return row_observation(self.core, 0, sensors, 0)

    def render(self):
        """The agent's RGB view (``render_mode="rgb_array"``)."""
        if self.render_mode == "rgb_array":
            if self._last_rgb is None:
                return self.core.sensors(np.array([0]))["rgb"][0] if self.cfg.rgb else None
            return self._last_rgb
        return None

    def topdown(self, pixels_per_meter: float = 40.0) -> np.ndarray:
        """Top-down map with the house, reference path, goal radius and the trajectory so far."""
        return self.core.topdown(0, pixels_per_meter)


class VLNCEVectorEnv(VectorEnv):
    """N agents, each in its own episode and house, stepped with one render and one collision launch.

    Autoreset is ``NEXT_STEP`` (gymnasium's default): the step after an episode ends resets that
    sub-environment and returns its first observation, with reward 0 and no termination.
    Sub-environment ``i`` is seeded ``seed + i`` by ``reset(seed=seed)``, as ``SyncVectorEnv``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        config: VLNCEConfig | None = None,
        episodes: list[Episode] | None = None,
        scenes: SceneStore | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ):
        if num_envs < 1:
            raise ValueError(f"VLNCEVectorEnv: num_envs must be >= 1, got {num_envs}")
        cfg = config or VLNCEConfig()
        for k, v in overrides.items():
            if not hasattr(cfg, k):
                raise TypeError(f"VLNCEVectorEnv: unknown option {k!r}")
            setattr(cfg, k, v)
        self.cfg = cfg
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.source = EpisodeSource(cfg, episodes, scenes)
        self.core = BatchCore(cfg, self.source, num_envs)
        self.single_observation_space = observation_space(cfg, self.source.vocab_size)
        self.single_action_space = spaces.Discrete(4)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rngs = [np.random.default_rng() for _ in range(num_envs)]
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._last_rgb: np.ndarray | None = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset: got {len(seeds)} seeds for {self.num_envs} envs")
            self._rngs = [gym.utils.seeding.np_random(s)[0] for s in seeds]
        infos: dict = {}
        for i in range(self.num_envs):
            self.core.begin(i, self.source.pick(self._rngs[i], options))
            infos = self._add_info(infos, self.core.info(i), i)
        self._autoreset[:] = False
        return self._observe(np.arange(self.num_envs)), infos

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or not all(self.single_action_space.contains(a) for a in actions.tolist()):
            raise ValueError(f"VLNCEVectorEnv.step: actions must be {self.num_envs} ids in 0..3, got {actions.tolist()!r}")
        core = self.core
        n = self.num_envs
        rewards = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        before = core.distance.copy()
        resetting = np.flatnonzero(self._autoreset)
        for i in resetting:
            core.begin(i, self.source.pick(self._rngs[i], None))
        active = np.flatnonzero(~self._autoreset)
        acts = actions[active].astype(np.int64)
        stopping = active[acts == STOP]
        moving = active[acts != STOP]
        core.collided[stopping] = False
        core.act(moving, actions[moving].astype(np.int64))
        terminated[stopping] = True
        truncated[moving] = core.steps[moving] >= self.cfg.max_steps
        infos: dict = {}
        for i in range(n):
            if self._autoreset[i]:
                info = core.info(i)
            else:
                rewards[i] = 0.0 if np.isnan(before[i]) else float(before[i] - core.distance[i])
                info = core.info(i)
                if terminated[i] or truncated[i]:
                    metrics = core.finish(i, called_stop=bool(terminated[i]))
                    info.update(metrics)
                    if metrics.get("success", 0.0) > 0:
                        rewards[i] += self.cfg.success_reward
            infos = self._add_info(infos, info, i)
        self._autoreset = terminated | truncated
        return self._observe(np.arange(n)), rewards, terminated, truncated, infos

    def _observe(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        sensors = self.core.sensors(rows)
        self._last_rgb = sensors.get("rgb")
        per_row = [row_observation(self.core, int(r), sensors, k) for k, r in enumerate(rows)]
        return {key: np.stack([o[key] for o in per_row]) for key in self.single_observation_space.spaces}

    def render(self):
        """The RGB views of all sub-environments, ``(N, H, W, 3)``."""
        return self._last_rgb if self.render_mode == "rgb_array" else None
