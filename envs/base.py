"""Episode plumbing shared by the low-level and the waypoint environments.

Subclasses say how an action is checked (``_parse``), how a batch of parsed actions moves the
agents (``_apply``), how observations are made (``_observations``) and the step limit
(``_max_steps``); resetting, STOP and truncation, rewards, metrics, seeding and autoreset
live here once, for the single env (one row of a :class:`BatchCore`) and the native vector
env (N rows) alike.
"""

from __future__ import annotations

import abc
import collections
import multiprocessing
import sys
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from tinav.data import Episode, SceneStore
from tinav.envs.core import BatchCore, EpisodeSource, VLNCEConfig
from tinav.envs.view import Privileged, view_of
from tinav.errors import InputError


def configure(name: str, config: VLNCEConfig | None, overrides: dict[str, Any], render_mode: str | None) -> VLNCEConfig:
    """A config with keyword overrides applied, after checking them and the render mode."""
    cfg = config or VLNCEConfig()
    for k, v in overrides.items():
        if not hasattr(cfg, k):
            # Python's own wording, which wrappers that retry without an option (TorchRL's frameskip) look for.
            raise TypeError(f"{name}.__init__() got an unexpected keyword argument {k!r} (not a VLNCEConfig field)")
        setattr(cfg, k, v)
    if render_mode not in (None, "rgb_array"):
        raise InputError(f"{name}: render_mode must be None or 'rgb_array', got {render_mode!r}")
    cfg.check(name)
    return cfg


def refuse_fork_workers(name: str) -> None:
    """A one-line error where gymnasium's ``AsyncVectorEnv`` is about to fork workers for this env.

    Taichi does not survive ``fork``: forked workers hang on their first render, silently. The check
    runs while ``AsyncVectorEnv`` builds its dummy env in the parent, before any worker starts.
    """
    frame = sys._getframe(1)
    while frame is not None:
        owner = frame.f_locals.get("self")
        if isinstance(owner, AsyncVectorEnv) and multiprocessing.get_context(owner.context).get_start_method() == "fork":
            raise InputError(
                f"{name}: AsyncVectorEnv with the 'fork' start method would hang (Taichi does not survive fork); pass "
                "vector_kwargs={'context': 'spawn'} (or 'forkserver') to gymnasium.make_vec, or use tinav.envs.make_vec's "
                "native batched env"
            )
        frame = frame.f_back


def row_outcome(core: BatchCore, row: int, before: float, terminated: bool, truncated: bool, success_reward: float) -> tuple[float, dict]:
    """Reward (decrease of the geodesic distance, plus the success bonus) and info of one row."""
    # No progress reward where the goal is unreachable (infinite distance) or absent (test split).
    reward = float(before - core.distance[row]) if np.isfinite(before) and np.isfinite(core.distance[row]) else 0.0
    info = core.info(row)
    if terminated or truncated:
        metrics = core.measures(row, called_stop=terminated)
        info.update(metrics)
        if metrics.get("success", 0.0) > 0:
            reward += success_reward
    return reward, info


class _Episodes(abc.ABC):
    """What both env kinds implement (see the module docstring)."""

    core: BatchCore
    cfg: VLNCEConfig
    _max_steps: int

    @abc.abstractmethod
    def _spaces(self) -> tuple[spaces.Space, spaces.Space]:
        """The single-agent observation and action spaces."""

    @abc.abstractmethod
    def _parse(self, action: Any, where: str) -> Any:
        """Check one agent's action; raise a one-line ValueError naming ``where`` if it is bad."""

    @abc.abstractmethod
    def _apply(self, rows: np.ndarray, actions: list) -> np.ndarray:
        """Move ``rows`` by their parsed actions; return which rows called STOP."""

    @abc.abstractmethod
    def _observations(self, rows: np.ndarray) -> list[dict[str, np.ndarray]]:
        """One observation dict per row."""

    def privileged(self) -> Privileged:
        """A read-only snapshot of what the experts, analyses and the demo may read beyond the observations (one row per env)."""
        return view_of(self.core)


def numpy_info(info: dict) -> dict:
    """``info`` with numpy scalars for Python numbers and bools (nested dicts too), as TorchRL's info readers expect."""
    out = {}
    for k, v in info.items():
        if isinstance(v, dict):
            v = numpy_info(v)
        elif isinstance(v, (bool, int, float)) and not isinstance(v, np.generic):
            v = np.bool_(v) if isinstance(v, bool) else np.int64(v) if isinstance(v, int) else np.float64(v)
        out[k] = v
    return out


class EpisodeEnv(_Episodes, gym.Env):
    """A single environment: one agent following one instruction at a time.

    Args:
        config: a :class:`VLNCEConfig`; keyword overrides of its fields are accepted too.
        episodes: episodes to draw from, instead of ``config.data``/``config.split``.
        scenes: where ``episodes`` find their houses (default: generated from their ids).
        render_mode: ``"rgb_array"`` returns the agent's RGB view.
    """

    def __init__(
        self,
        config: VLNCEConfig | None = None,
        episodes: list[Episode] | None = None,
        scenes: SceneStore | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ):
        refuse_fork_workers(type(self).__name__)
        self.cfg = configure(type(self).__name__, config, overrides, render_mode)
        self.render_mode = render_mode
        self.source = EpisodeSource(self.cfg, episodes, scenes)
        self.core = BatchCore(self.cfg, self.source, 1)
        self.observation_space, self.action_space = self._spaces()
        self._obs: dict[str, np.ndarray] | None = None
        self._done = True

    @property
    def episode(self) -> Episode | None:
        """The current episode."""
        return self.core.episode[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.core.begin(0, self.source.pick(self.np_random, options))
        self._done = False
        self._obs = self._observations(np.array([0]))[0]
        info = self.core.info(0)
        return self._obs, numpy_info(info | self.core.measures(0) if self.cfg.step_measures is not False else info)

    def step(self, action):
        parsed = self._parse(action, f"{type(self).__name__}.step")
        if self._done:
            raise RuntimeError(f"{type(self).__name__}.step: the episode has ended; call reset()")
        before = self.core.distance[0]
        terminated = bool(self._apply(np.array([0]), [parsed])[0])
        truncated = bool(not terminated and self.core.steps[0] >= self._max_steps)  # a Python bool, as SB3 checks
        reward, info = row_outcome(self.core, 0, before, terminated, truncated, self.cfg.success_reward)
        if not (terminated or truncated) and self.cfg.step_measures is not False:
            info.update(self.core.measures(0))  # Habitat's measures on every step, so an outer TimeLimit loses none
        self._done = terminated or truncated
        self._obs = self._observations(np.array([0]))[0]
        return self._obs, reward, terminated, truncated, numpy_info(info)

    def topdown(self, pixels_per_meter: float = 40.0) -> np.ndarray:
        """Top-down map with the house, reference path, goal radius and the trajectory so far."""
        return self.core.topdown(0, pixels_per_meter)


class EpisodeVectorEnv(_Episodes, VectorEnv):
    """N agents, each in its own episode and house, advanced together.

    Autoreset is ``NEXT_STEP`` (gymnasium's default): the step after an episode ends resets that
    sub-environment and returns its first observation, with reward 0 and no termination.
    ``autoreset_mode="same_step"`` starts the next episode in the step that ends one, with the last
    observation and info in ``info["final_obs"]`` and ``info["final_info"]`` (SB3's way).
    ``autoreset_mode="disabled"`` (TorchRL's preferred mode) never resets by itself: a row that ended
    refuses to step until ``reset(options={"reset_mask": mask})`` starts it again; the other rows keep
    their episodes and their last observation, as gymnasium's ``SyncVectorEnv`` does.
    Sub-environment ``i`` is seeded ``seed + i`` by ``reset(seed=seed)``, as ``SyncVectorEnv``.

    ``reset(options={"episode_queue": ids})`` plays the listed episodes first, in order: the
    reset and every later autoreset take the next queued id while any is left; then the idle
    rows replay the last queued episode (its house and distance field are cached, where a random
    episode in another house costs a new grid graph, about 0.2 s, every time it begins).
    :attr:`from_queue` tells which rows are in a queued episode, so a batched evaluation can
    run a split with N rows and count each episode once. Without a queue (or an empty one) the
    rows play random episodes.
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}
    autoreset_mode = AutoresetMode.NEXT_STEP
    """Gymnasium's autoreset mode, as an attribute too (TorchRL reads it there); see the class docstring."""

    def __init__(
        self,
        num_envs: int,
        config: VLNCEConfig | None = None,
        episodes: list[Episode] | None = None,
        scenes: SceneStore | None = None,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **overrides: Any,
    ):
        name = type(self).__name__
        if num_envs < 1:
            raise InputError(f"{name}: num_envs must be >= 1, got {num_envs}")
        modes = {m.value.lower(): m for m in AutoresetMode}  # "nextstep", "samestep", "disabled"
        mode = modes.get(str(getattr(autoreset_mode, "value", autoreset_mode)).replace("_", "").lower())
        if mode is None:
            raise InputError(f"{name}: autoreset_mode must be 'next_step', 'same_step' or 'disabled', got {autoreset_mode!r}")
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        # The registered spec's step limit, which gymnasium.make_vec passes on; an explicit max_steps wins over it.
        spec_limit = overrides.pop("max_episode_steps", None)
        explicit = "max_steps" in overrides or config is not None
        self.cfg = configure(name, config, overrides, render_mode)
        self._spec_limit = None if explicit or spec_limit is None else int(spec_limit)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.source = EpisodeSource(self.cfg, episodes, scenes)
        self.core = BatchCore(self.cfg, self.source, num_envs)
        self.single_observation_space, self.single_action_space = self._spaces()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rngs = [np.random.default_rng() for _ in range(num_envs)]
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._obs: dict[str, np.ndarray] | None = None
        self._queue: collections.deque = collections.deque()
        self._last_queued: int | None = None
        self.from_queue = np.zeros(num_envs, dtype=bool)

    @abc.abstractmethod
    def _split_actions(self, actions: Any) -> list:
        """The N per-row actions of a batched action."""

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if seed is not None:
            if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
                seeds = [int(seed) + i for i in range(self.num_envs)]
            elif isinstance(seed, (list, tuple, np.ndarray)):
                seeds = list(seed)
            else:
                raise InputError(f"reset: seed must be None, an integer or a list of {self.num_envs} integers, got {seed!r}")
            if len(seeds) != self.num_envs:
                raise InputError(f"reset: got {len(seeds)} seeds for {self.num_envs} envs")
            if any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0 for s in seeds):
                raise InputError(f"reset: seeds must be integers >= 0, got {seeds!r}")
        options = dict(options or {})
        mask = self._reset_mask(options.pop("reset_mask"), options) if "reset_mask" in options else None
        if seed is not None:  # a partial reset reseeds only its rows, as SyncVectorEnv's
            for i in range(self.num_envs) if mask is None else np.flatnonzero(mask):
                self._rngs[i] = gym.utils.seeding.np_random(seeds[i])[0]
        if mask is not None:
            return self._reset_rows(mask, options)
        queue = options.pop("episode_queue", None)
        self._queue = collections.deque()
        self._last_queued = None
        if queue is not None:
            missing = [q for q in queue if q not in self.source.by_id]
            if missing:
                raise InputError(f"reset: options['episode_queue'] holds ids not in this split: {missing[:5]}")
            self._queue.extend(queue)
        infos: dict = {}
        for i in range(self.num_envs):
            self._begin(i, options)
            info = self.core.info(i) | (self.core.measures(i) if self.cfg.step_measures else {})
            infos = self._add_info(infos, info, i)
        self._autoreset[:] = False
        return self._stack(np.arange(self.num_envs)), infos

    def _reset_mask(self, mask: Any, options: dict) -> np.ndarray:
        """``options["reset_mask"]`` checked as gymnasium checks it (one line naming the option)."""
        where = f"{type(self).__name__}.reset: options['reset_mask']"
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            got = f"{mask.dtype} array of shape {mask.shape}" if isinstance(mask, np.ndarray) else type(mask).__name__
            raise InputError(f"{where} must be a bool numpy array of shape ({self.num_envs},), got {got}")
        if not mask.any():
            raise InputError(f"{where} must reset at least one row")
        if "episode_queue" in options:
            raise InputError(f"{where}: the rows reset continue the queue of the last full reset; pass no 'episode_queue'")
        return mask

    def _reset_rows(self, mask: np.ndarray, options: dict):
        """Reset only the rows of ``mask`` (gymnasium's partial reset, for ``autoreset_mode="disabled"``).

        The other rows keep their episodes and their last observation; ``infos`` holds the reset rows only.
        """
        if self._obs is None:
            raise InputError(f"{type(self).__name__}.reset: options['reset_mask'] needs a full reset() first")
        rows = np.flatnonzero(mask)
        infos: dict = {}
        for i in rows:
            self._begin(int(i), options)
            infos = self._add_info(infos, self.core.info(i) | (self.core.measures(i) if self.cfg.step_measures else {}), int(i))
        self._autoreset[rows] = False
        obs = {k: v.copy() for k, v in self._obs.items()}
        for i, fresh in zip(rows, self._observations(rows)):
            for k in obs:
                obs[k][i] = fresh[k]
        self._obs = obs
        return dict(obs), infos

    def step(self, actions):
        name = type(self).__name__
        if any(e is None for e in self.core.episode):
            raise RuntimeError(f"{name}.step: call reset() first")
        if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset.any():
            rows = np.flatnonzero(self._autoreset).tolist()
            raise InputError(
                f"{name}.step: rows {rows} ended and autoreset_mode is 'disabled'; reset(options={{'reset_mask': ...}}) them first"
            )
        parsed = [self._parse(a, f"{name}.step[{i}]") for i, a in enumerate(self._split_actions(actions))]
        core, n = self.core, self.num_envs
        rewards = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        before = core.distance.copy()
        for i in np.flatnonzero(self._autoreset):  # NEXT_STEP's reset steps (DISABLED refused them above)
            self._begin(i, None)
        active = np.flatnonzero(~self._autoreset)
        stopped = self._apply(active, [parsed[i] for i in active])
        terminated[active] = stopped
        moving = active[~stopped]
        limit = self._max_steps if self._spec_limit is None else min(self._max_steps, self._spec_limit)
        truncated[moving] = core.steps[moving] >= limit
        row_infos = []
        for i in range(n):
            if self._autoreset[i]:
                info = core.info(i) | (core.measures(i) if self.cfg.step_measures else {})
            else:
                rewards[i], info = row_outcome(core, i, before[i], bool(terminated[i]), bool(truncated[i]), self.cfg.success_reward)
                if self.cfg.step_measures and not (terminated[i] or truncated[i]):
                    info.update(core.measures(i))
            row_infos.append(info)
        obs = self._stack(np.arange(n))
        infos: dict = {}
        ended = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            # gymnasium's SAME_STEP: an ended row starts its next episode now; its last observation and info go
            # into final_obs and final_info, and its row holds the new episode's first observation and info.
            rows = np.flatnonzero(ended)
            for i in rows:
                infos = self._add_info(infos, {"final_obs": {k: v[i].copy() for k, v in obs.items()}, "final_info": row_infos[i]}, i)
                self._begin(i, None)
                row_infos[i] = core.info(i) | (core.measures(i) if self.cfg.step_measures else {})
            for i, fresh in zip(rows, self._observations(rows) if len(rows) else []):
                for k in obs:
                    obs[k][i] = fresh[k]
        else:
            self._autoreset = ended
        for i in range(n):
            infos = self._add_info(infos, row_infos[i], i)
        return obs, rewards, terminated, truncated, infos

    # SyncVectorEnv's interface to its sub-environments. The native env has one batched core, not N envs: a name
    # is looked up on this env and holds for every row, except the per-row state below (one value per row).
    _PER_ROW = ("episode", "position", "heading", "steps", "collided", "collisions", "distance")

    def get_attr(self, name: str) -> tuple:
        """``name`` of every sub-environment: one value per row."""
        if name in self._PER_ROW:
            return tuple(getattr(self.core, name))
        if not hasattr(self, name):
            raise AttributeError(f"{type(self).__name__}.get_attr: no attribute {name!r}")
        return (getattr(self, name),) * self.num_envs

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple:
        """Call ``name`` (or read it, if it is not callable) for every sub-environment: one result per row."""
        if name in self._PER_ROW:
            return self.get_attr(name)
        attr = getattr(self, name, None)
        if attr is None:
            raise AttributeError(f"{type(self).__name__}.call: no attribute {name!r}")
        value = attr(*args, **kwargs) if callable(attr) else attr
        return (value,) * self.num_envs

    def set_attr(self, name: str, values: Any) -> None:
        """Set ``name`` on every sub-environment; here one value for all of them (a list must hold equal values)."""
        if name in self._PER_ROW:
            raise AttributeError(f"{type(self).__name__}.set_attr: {name!r} is simulator state; reset() or step() change it")
        if isinstance(values, (list, tuple)):
            if len(values) != self.num_envs:
                raise InputError(f"{type(self).__name__}.set_attr: got {len(values)} values for {self.num_envs} envs")
            if any(v != values[0] for v in values):
                raise InputError(f"{type(self).__name__}.set_attr: the native env shares {name!r} across rows; got different values")
            values = values[0]
        setattr(self, name, values)

    def _begin(self, row: int, options: dict | None) -> None:
        """Start row ``row``'s next episode: the next queued one, else as ``options`` say."""
        if self._queue:
            self.core.begin(row, self.source.episodes[self.source.by_id[self._queue[0]]])
            self._last_queued = self._queue.popleft()  # only once the episode was accepted
            self.from_queue[row] = True
        elif self._last_queued is not None:
            self.core.begin(row, self.source.episodes[self.source.by_id[self._last_queued]])
            self.from_queue[row] = False
        else:
            self.core.begin(row, self.source.pick(self._rngs[row], options))
            self.from_queue[row] = False

    def _stack(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        per_row = self._observations(rows)
        self._obs = {key: np.stack([o[key] for o in per_row]) for key in self.single_observation_space.spaces}
        return dict(self._obs)  # the caller's dict: a wrapper that replaces its values (TorchRL's) leaves ours

    def render(self):
        """The sub-environments' RGB views (``render_mode="rgb_array"``)."""
        if self.render_mode == "rgb_array" and self._obs is not None and "rgb" in self._obs:
            return self._obs["rgb"]
        return None
