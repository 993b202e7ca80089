"""``tinav/VLNCE-Waypoint-v0``: BG-CMA's high-level environment over waypoints.

An action is a dict ``{"stop": 0 or 1, "heading": offset, "distance": metres}``. With ``stop=1``
the episode ends. Otherwise the agent turns to ``heading + offset`` (radians, positive left)
and takes ``int(distance / 0.25)`` MOVE_FORWARD steps with sliding; that whole move is one
step, at most 20 per episode. The observation holds a 12-view panorama, view ``k`` looking at
``heading + k * 30°`` (counter-clockwise), rendered for every agent in one batched call.
Metrics are computed on the low-level positions of every forward step.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from tinav.envs.core import BatchCore, EpisodeSource, VLNCEConfig
from tinav.envs.vlnce import observation_space, row_observation

from tinav.data import Episode, SceneStore
from tinav.sim import wrap_angles

NUM_VIEWS = 12
VIEW_OFFSETS = np.arange(NUM_VIEWS) * (2 * np.pi / NUM_VIEWS)
MAX_DECISIONS = 20
MAX_DISTANCE = 3.0


def action_space() -> spaces.Dict:
    """The waypoint action space."""
    return spaces.Dict(
        {
            "stop": spaces.Discrete(2),
            "heading": spaces.Box(-np.pi, np.pi, (), np.float32),
            "distance": spaces.Box(0.0, MAX_DISTANCE, (), np.float32),
        }
    )


def _check_action(space: spaces.Dict, action: Any, where: str) -> tuple[bool, float, float]:
    if not isinstance(action, dict) or set(action) != {"stop", "heading", "distance"}:
        raise ValueError(f"{where}: action must be a dict with keys stop, heading, distance; got {action!r}")
    stop = int(np.asarray(action["stop"]))
    heading = float(np.asarray(action["heading"]))
    distance = float(np.asarray(action["distance"]))
    if stop not in (0, 1):
        raise ValueError(f"{where}: action['stop'] must be 0 or 1, got {action['stop']!r}")
    if not (np.isfinite(heading) and -np.pi - 1e-6 <= heading <= np.pi + 1e-6):
        raise ValueError(f"{where}: action['heading'] must be in [-pi, pi], got {heading!r}")
    if not (np.isfinite(distance) and 0.0 <= distance <= MAX_DISTANCE + 1e-6):
        raise ValueError(f"{where}: action['distance'] must be in [0, {MAX_DISTANCE}], got {distance!r}")
    return bool(stop), heading, distance


class _WaypointMixin:
    """Executes waypoint moves for a set of rows of a :class:`BatchCore`."""

    core: BatchCore
    cfg: VLNCEConfig

    def _execute(self, rows: np.ndarray, headings: np.ndarray, distances: np.ndarray) -> None:
        core = self.core
        core.heading[rows] = wrap_angles(core.heading[rows] + headings)
        core.collided[rows] = False
        steps = (distances / self.cfg.forward_step + 1e-6).astype(np.int64)
        for k in range(int(steps.max(initial=0))):
            go = rows[steps > k]
            new, hit = core.mover.forward([core.scene[r] for r in go], core.position[go], core.heading[go], rows=go)
            core.position[go] = new
            core.collided[go] |= hit
            for r in go:
                core.record(r)
        core.steps[rows] += 1

    def _panorama(self, rows: np.ndarray) -> list[dict[str, np.ndarray]]:
        sensors = self.core.sensors(rows, VIEW_OFFSETS)
        grouped = {k: v.reshape(len(rows), NUM_VIEWS, *v.shape[1:]) for k, v in sensors.items()}
        return [row_observation(self.core, int(r), grouped, k) for k, r in enumerate(rows)]


class WaypointEnv(_WaypointMixin, gym.Env):
    """One agent choosing waypoints (heading offset, distance) or STOP. Arguments as :class:`VLNCEEnv`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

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
                raise TypeError(f"WaypointEnv: unknown option {k!r}")
            setattr(cfg, k, v)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"WaypointEnv: render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.cfg = cfg
        self.render_mode = render_mode
        self.source = EpisodeSource(cfg, episodes, scenes)
        self.core = BatchCore(cfg, self.source, 1)
        self.observation_space = observation_space(cfg, self.source.vocab_size, views=NUM_VIEWS)
        self.action_space = action_space()
        self._obs: dict | None = None
        self._done = True

    @property
    def episode(self) -> Episode | None:
        """The current episode."""
        return self.core.episode[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.core.begin(0, self.source.pick(self.np_random, options))
        self._done = False
        self._obs = self._panorama(np.array([0]))[0]
        return self._obs, self.core.info(0)

    def step(self, action):
        stop, heading, distance = _check_action(self.action_space, action, "WaypointEnv.step")
        if self._done:
            raise RuntimeError("WaypointEnv.step: the episode has ended; call reset()")
        core = self.core
        before = core.distance[0]
        if stop:
            core.collided[0] = False
        else:
            self._execute(np.array([0]), np.array([heading]), np.array([distance]))
        terminated = stop
        truncated = not stop and core.steps[0] >= MAX_DECISIONS
        reward = 0.0 if np.isnan(before) else float(before - core.distance[0])
        info = core.info(0)
        if terminated or truncated:
            metrics = core.finish(0, called_stop=terminated)
            info.update(metrics)
            if metrics.get("success", 0.0) > 0:
                reward += self.cfg.success_reward
            self._done = True
        self._obs = self._panorama(np.array([0]))[0]
        return self._obs, reward, terminated, truncated, info

    def render(self):
        """The front view of the panorama (``render_mode="rgb_array"``)."""
        if self.render_mode == "rgb_array" and self._obs is not None and "rgb" in self._obs:
            return self._obs["rgb"][0]
        return None

    def topdown(self, pixels_per_meter: float = 40.0) -> np.ndarray:
        """Top-down map with the house, reference path, goal radius and trajectory."""
        return self.core.topdown(0, pixels_per_meter)


class WaypointVectorEnv(_WaypointMixin, VectorEnv):
    """N waypoint agents stepped together: one panorama render launch per decision step."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4, "autoreset_mode": AutoresetMode.NEXT_STEP}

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
            raise ValueError(f"WaypointVectorEnv: num_envs must be >= 1, got {num_envs}")
        cfg = config or VLNCEConfig()
        for k, v in overrides.items():
            if not hasattr(cfg, k):
                raise TypeError(f"WaypointVectorEnv: unknown option {k!r}")
            setattr(cfg, k, v)
        self.cfg = cfg
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.source = EpisodeSource(cfg, episodes, scenes)
        self.core = BatchCore(cfg, self.source, num_envs)
        self.single_observation_space = observation_space(cfg, self.source.vocab_size, views=NUM_VIEWS)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rngs = [np.random.default_rng() for _ in range(num_envs)]
        self._autoreset = np.zeros(num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            self._rngs = [gym.utils.seeding.np_random(s)[0] for s in seeds]
        infos: dict = {}
        for i in range(self.num_envs):
            self.core.begin(i, self.source.pick(self._rngs[i], options))
            infos = self._add_info(infos, self.core.info(i), i)
        self._autoreset[:] = False
        return self._stack(self._panorama(np.arange(self.num_envs))), infos

    def step(self, actions: dict):
        n = self.num_envs
        try:
            per_row = [
                _check_action(None, {k: np.asarray(v)[i] for k, v in actions.items()}, f"WaypointVectorEnv.step[{i}]") for i in range(n)
            ]
        except (AttributeError, IndexError, TypeError):
            raise ValueError(f"WaypointVectorEnv.step: actions must be a dict of {n}-long arrays stop, heading, distance") from None
        core = self.core
        rewards = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        before = core.distance.copy()
        for i in np.flatnonzero(self._autoreset):
            core.begin(i, self.source.pick(self._rngs[i], None))
        active = np.flatnonzero(~self._autoreset)
        stop = np.array([per_row[i][0] for i in active], dtype=bool)
        moving = active[~stop]
        core.collided[active[stop]] = False
        self._execute(moving, np.array([per_row[i][1] for i in moving]), np.array([per_row[i][2] for i in moving]))
        terminated[active[stop]] = True
        truncated[moving] = core.steps[moving] >= MAX_DECISIONS
        infos: dict = {}
        for i in range(n):
            info = core.info(i)
            if not self._autoreset[i]:
                rewards[i] = 0.0 if np.isnan(before[i]) else float(before[i] - core.distance[i])
                if terminated[i] or truncated[i]:
                    metrics = core.finish(i, called_stop=bool(terminated[i]))
                    info.update(metrics)
                    if metrics.get("success", 0.0) > 0:
                        rewards[i] += self.cfg.success_reward
            infos = self._add_info(infos, info, i)
        self._autoreset = terminated | truncated
        return self._stack(self._panorama(np.arange(n))), rewards, terminated, truncated, infos

    def _stack(self, per_row: list[dict]) -> dict[str, np.ndarray]:
        return {key: np.stack([o[key] for o in per_row]) for key in self.single_observation_space.spaces}
