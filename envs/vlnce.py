"""``tinav/VLNCE-v0``: the low-level VLN-CE environment, single and natively vectorised.

Actions are VLN-CE's: 0 STOP, 1 MOVE_FORWARD (0.25 m), 2 TURN_LEFT (15°), 3 TURN_RIGHT (15°).
An episode terminates on STOP and is truncated after ``max_steps`` (500) steps. The reward is
the decrease of the geodesic distance to the goal, plus ``success_reward`` on a successful STOP.
``info`` carries ``position``, ``heading``, ``collided`` and ``distance_to_goal``, and at the end
of an episode the VLN-CE metrics (``trajectory_length``, ``navigation_error``, ``ndtw``,
``sdtw``, ``oracle_success``, ``success``, ``spl``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from tinav.actions import STOP, wrap_angle
from tinav.envs.base import EpisodeEnv, EpisodeVectorEnv
from tinav.envs.core import BatchCore, VLNCEConfig
from tinav.errors import InputError
from tinav.nav import RouteFollower, ShortestPathFollower


def observation_space(cfg: VLNCEConfig, vocab_size: int, views: int | None = None) -> spaces.Dict:
    """The observation space; ``views`` adds a leading panorama axis to the image sensors."""
    lead = () if views is None else (views,)
    h, w = cfg.height, cfg.width
    d: dict[str, spaces.Space] = {}
    if cfg.rgb:
        d["rgb"] = spaces.Box(0, 255, (*lead, h, w, 3), np.uint8)
    if cfg.depth:
        dh, dw = cfg.depth_height or h, cfg.depth_width or w
        d["depth"] = spaces.Box(0.0, 1.0 if cfg.normalize_depth else cfg.max_depth, (*lead, dh, dw, 1), np.float32)
    if cfg.semantic:
        d["semantic"] = spaces.Box(0, np.iinfo(np.int32).max, (*lead, h, w), np.int32)
    d["instruction"] = spaces.Box(0, max(vocab_size - 1, 1), (cfg.instruction_length,), np.int64)
    if cfg.heading:
        d["heading"] = spaces.Box(-np.pi, np.pi, (1,), np.float32)
    if cfg.compass:
        d["compass"] = spaces.Box(-np.pi, np.pi, (1,), np.float32)
    if cfg.oracle_action and views is None:
        d["oracle_action"] = spaces.Box(0, 3, (1,), np.int64)
    return spaces.Dict(d)


def row_observation(core: BatchCore, row: int, sensors: dict[str, np.ndarray], k: int) -> dict[str, np.ndarray]:
    """Assemble row ``row``'s observation from entry ``k`` of batched sensor arrays."""
    obs = {name: arr[k] for name, arr in sensors.items()}
    obs["instruction"] = core.instruction(row)
    if core.cfg.heading:
        obs["heading"] = np.array([wrap_angle(core.heading[row])], np.float32)
    if core.cfg.compass:
        obs["compass"] = np.array([wrap_angle(core.heading[row] - core.start_heading[row])], np.float32)
    return obs


class _LowLevel:
    """VLN-CE's four actions, one render launch for every row."""

    core: BatchCore
    cfg: VLNCEConfig

    @property
    def _max_steps(self) -> int:
        return self.cfg.max_steps

    def _spaces(self):
        return observation_space(self.cfg, self.source.vocab_size), spaces.Discrete(4)

    def _parse(self, action: Any, where: str) -> int:
        if not spaces.Discrete(4).contains(action):
            raise InputError(f"{where}: action {action!r} is outside Discrete(4) (0 STOP, 1 FORWARD, 2 LEFT, 3 RIGHT)")
        return int(action)

    def _apply(self, rows: np.ndarray, actions: list) -> np.ndarray:
        acts = np.asarray(actions, dtype=np.int64).reshape(len(rows))
        stop = acts == STOP
        self.core.collided[rows[stop]] = False
        self.core.act(rows[~stop], acts[~stop])
        return stop

    def _observations(self, rows: np.ndarray) -> list[dict[str, np.ndarray]]:
        sensors = self.core.sensors(rows)
        out = [row_observation(self.core, int(r), sensors, k) for k, r in enumerate(rows)]
        if self.cfg.oracle_action:
            for o, r in zip(out, rows):
                o["oracle_action"] = np.array([self._oracle_action(int(r))], np.int64)
        return out

    def _oracle_action(self, row: int) -> int:
        """The shortest-path follower's next action from ``row``'s pose, asked afresh (its memory of the episode cleared)."""
        core, episode = self.core, self.core.episode[row]
        if episode.goal_position is None:
            return STOP
        followers = self.__dict__.setdefault("_followers", {})  # one per house: its grid and goal fields are cached
        follower = followers.get(episode.scene_id)
        if follower is None:
            cfg = self.cfg
            if core.scene[row].multifloor:  # a building: the route through the stairs
                follower = RouteFollower(core.scene[row], turn_angle=math.radians(cfg.turn_angle))
            else:
                follower = ShortestPathFollower(
                    core.scene[row], turn_angle=math.radians(cfg.turn_angle), forward_step=cfg.forward_step, radius=cfg.agent_radius
                )
            followers[episode.scene_id] = follower
        follower.reset()
        return int(follower.get_next_action(core.position[row], float(core.heading[row]), episode.goal_position))


class VLNCEEnv(_LowLevel, EpisodeEnv):
    """One agent following one instruction with VLN-CE's low-level actions. Arguments: see :class:`EpisodeEnv`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def render(self):
        """The agent's RGB view (``render_mode="rgb_array"``)."""
        if self.render_mode == "rgb_array" and self._obs is not None:
            return self._obs.get("rgb")
        return None


class VLNCEVectorEnv(_LowLevel, EpisodeVectorEnv):
    """N low-level agents stepped with one render launch and one collision launch per step."""

    metadata = {**EpisodeVectorEnv.metadata, "render_fps": 10}

    def _split_actions(self, actions: Any) -> list:
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise InputError(f"VLNCEVectorEnv.step: actions must be {self.num_envs} ids in 0..3, got shape {actions.shape}")
        return actions.tolist()
