"""``tinav/VLNCE-Waypoint-v0``: BG-CMA's high-level environment over waypoints.

An action is a dict ``{"stop": 0 or 1, "heading": offset, "distance": metres}``. With ``stop=1``
the episode ends. Otherwise the agent turns to ``heading + offset`` (radians, positive left)
and takes ``int(distance / 0.25)`` MOVE_FORWARD steps with sliding; that whole move is one
step, at most 20 per episode. The observation holds a 12-view panorama, view ``k`` looking at
``heading + k * 30°`` (counter-clockwise), rendered for every agent in one batched call.
Metrics are computed on the low-level positions of every forward step.

With ``waypoint_follower=True`` a move is instead carried out by a point-goal follower in
``tinav/VLNCE-v0``'s action space (:func:`follow`): it turns by ``turn_angle`` toward the waypoint
until it faces it within half a turn, and takes MOVE_FORWARD steps, re-aiming before each, until it is
within half a step of the waypoint, has taken the straight move's number of steps, or is blocked.
The low-level actions of each row's last move are in ``env.follower_actions``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from tinav import timing
from tinav.actions import MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, wrap_angles
from tinav.envs.base import EpisodeEnv, EpisodeVectorEnv
from tinav.envs.core import BatchCore, VLNCEConfig
from tinav.envs.vlnce import observation_space, row_observation
from tinav.errors import InputError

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


class _Waypoints:
    """Waypoint moves for a set of rows of a :class:`BatchCore`, and their panoramas."""

    core: BatchCore
    cfg: VLNCEConfig
    _max_steps = MAX_DECISIONS

    def _spaces(self):
        return observation_space(self.cfg, self.source.vocab_size, views=NUM_VIEWS), action_space()

    def _parse(self, action: Any, where: str) -> tuple[bool, float, float]:
        if not isinstance(action, dict) or set(action) != {"stop", "heading", "distance"}:
            raise InputError(f"{where}: action must be a dict with keys stop, heading, distance; got {action!r}")
        raw_stop = np.asarray(action["stop"])
        if raw_stop.shape != () or raw_stop.dtype.kind not in "biu":
            raise InputError(f"{where}: action['stop'] must be the integer 0 or 1, got {action['stop']!r}")
        try:
            stop = int(raw_stop)
            # A one-element array counts as its number: TorchRL's Box actions arrive with shape (1,).
            heading, distance = (float(np.asarray(action[k], dtype=np.float64).reshape(())) for k in ("heading", "distance"))
        except (TypeError, ValueError):
            raise InputError(f"{where}: action values must be numbers, got {action!r}") from None
        if stop not in (0, 1):
            raise InputError(f"{where}: action['stop'] must be 0 or 1, got {action['stop']!r}")
        if not (np.isfinite(heading) and -np.pi - 1e-6 <= heading <= np.pi + 1e-6):
            raise InputError(f"{where}: action['heading'] must be in [-pi, pi], got {heading!r}")
        if not (np.isfinite(distance) and 0.0 <= distance <= MAX_DISTANCE + 1e-6):
            raise InputError(f"{where}: action['distance'] must be in [0, {MAX_DISTANCE}], got {distance!r}")
        return bool(stop), heading, distance

    def _apply(self, rows: np.ndarray, actions: list) -> np.ndarray:
        core = self.core
        stop = np.array([a[0] for a in actions], dtype=bool).reshape(len(rows))
        core.collided[rows] = False
        self.follower_actions: dict[int, list[int]] = {}
        moving = rows[~stop]
        if len(moving):
            offsets = np.array([a[1] for a, s in zip(actions, stop) if not s])
            distances = np.array([a[2] for a, s in zip(actions, stop) if not s])
            if self.cfg.waypoint_follower:
                self.follower_actions = follow(core, moving, offsets, distances)
                core.steps[moving] += 1
                return stop
            steps = (distances / self.cfg.forward_step + 1e-6).astype(np.int64)
            core.heading[moving] = wrap_angles(core.heading[moving] + offsets)
            moved: dict[int, list[np.ndarray]] = {int(r): [] for r in moving}
            for k in range(int(steps.max(initial=0))):
                go = moving[steps > k]
                with timing.section("env: move"):
                    new, hit = core.mover.forward([core.scene[r] for r in go], core.position[go], core.heading[go])
                core.position[go] = new
                core.collided[go] |= hit
                core.collisions[go] += np.asarray(hit, dtype=bool)
                for r, p in zip(go, new):
                    moved[int(r)].append(p.copy())
            for r, positions in moved.items():  # the whole move's steps at once: one distance query per row
                if positions:
                    core.record_steps(r, np.stack(positions))
            core.steps[moving] += 1
        return stop

    def _observations(self, rows: np.ndarray) -> list[dict[str, np.ndarray]]:
        sensors = self.core.sensors(rows, VIEW_OFFSETS)
        grouped = {k: v.reshape(len(rows), NUM_VIEWS, *v.shape[1:]) for k, v in sensors.items()}
        return [row_observation(self.core, int(r), grouped, k) for k, r in enumerate(rows)]


def follow(core: BatchCore, rows: np.ndarray, offsets: np.ndarray, distances: np.ndarray) -> dict[int, list[int]]:
    """Walk ``rows`` to their waypoints (``offsets`` from their headings, ``distances`` away) in low-level actions.

    Each row takes at most ``int(distance / forward_step)`` MOVE_FORWARD steps (the straight move's
    count) and twice that plus 12 actions in all. Before each action it turns by ``turn_angle``
    toward the waypoint if its bearing is more than half a turn off, else steps forward; it ends
    within half a step of the waypoint, when a step is blocked (moves under 1 cm), or out of steps.
    The positions of every forward step are recorded, as a straight move records them. Returns
    each row's actions.
    """
    cfg = core.cfg
    half_turn = np.radians(cfg.turn_angle) / 2
    aim = core.heading[rows] + offsets  # heading 0 looks along -z, positive turns left
    target = core.position[rows].copy()
    target[:, 0] -= distances * np.sin(aim)
    target[:, 2] -= distances * np.cos(aim)
    forwards = (distances / cfg.forward_step + 1e-6).astype(np.int64)
    budget = 2 * forwards + 12
    actions: dict[int, list[int]] = {int(r): [] for r in rows}
    moved: dict[int, list[np.ndarray]] = {int(r): [] for r in rows}
    live = forwards > 0
    while live.any():
        idx = np.flatnonzero(live)
        r = rows[idx]
        d = target[idx] - core.position[r]
        remaining = np.hypot(d[:, 0], d[:, 2])
        err = wrap_angles(np.arctan2(-d[:, 0], -d[:, 2]) - core.heading[r])
        done = remaining < cfg.forward_step / 2
        turn = ~done & (np.abs(err) > half_turn)
        go = ~done & ~turn
        if turn.any():
            direction = np.sign(err[turn])
            core.heading[r[turn]] = core.mover.turn(core.heading[r[turn]], direction)
            for row, s in zip(r[turn], direction):
                actions[int(row)].append(TURN_LEFT if s > 0 else TURN_RIGHT)
        if go.any():
            g = r[go]
            with timing.section("env: move"):
                new, hit = core.mover.forward([core.scene[x] for x in g], core.position[g], core.heading[g])
            blocked = np.linalg.norm(new - core.position[g], axis=1) < 0.01
            core.position[g] = new
            core.collided[g] |= hit
            core.collisions[g] += np.asarray(hit, dtype=bool)
            for row, p in zip(g, new):
                actions[int(row)].append(MOVE_FORWARD)
                moved[int(row)].append(p.copy())
            forwards[idx[go]] -= 1
            live[idx[go][blocked]] = False
        budget[idx[~done]] -= 1
        live[idx[done]] = False
        live &= (forwards > 0) & (budget > 0)
    for row, positions in moved.items():
        if positions:
            core.record_steps(row, np.stack(positions))
    return actions


class WaypointEnv(_Waypoints, EpisodeEnv):
    """One agent choosing waypoints (heading offset, distance) or STOP. Arguments: see :class:`EpisodeEnv`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def render(self):
        """The front view of the panorama (``render_mode="rgb_array"``)."""
        if self.render_mode == "rgb_array" and self._obs is not None and "rgb" in self._obs:
            return self._obs["rgb"][0]
        return None


class WaypointVectorEnv(_Waypoints, EpisodeVectorEnv):
    """N waypoint agents stepped together: one panorama render launch per decision step."""

    metadata = {**EpisodeVectorEnv.metadata, "render_fps": 4}

    def _split_actions(self, actions: Any) -> list:
        n = self.num_envs
        try:
            if any(np.shape(v) != (n,) for v in actions.values()):
                raise IndexError
            return [{k: np.asarray(v)[i] for k, v in actions.items()} for i in range(n)]
        except (AttributeError, IndexError, TypeError):
            raise InputError(f"WaypointVectorEnv.step: actions must be a dict of {n}-long arrays stop, heading, distance") from None
