"""The shortest-path follower: VLN-CE actions toward a goal, or along a reference path, like habitat's ``ShortestPathFollower``."""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tinav.actions import FORWARD_STEP, MOVE_FORWARD, STOP, TURN_ANGLE, TURN_LEFT, TURN_RIGHT, wrap_angle, wrap_angles
from tinav.nav.geodesic import DistanceField, distance_field, distances, segments_free
from tinav.scene.scene import AGENT_RADIUS, Scene


class ShortestPathFollower:
    """The oracle that returns VLN-CE actions toward a goal, like habitat's follower.

    :meth:`get_next_action` returns STOP when the geodesic distance to the goal is below
    ``goal_radius``. Otherwise it aims at :meth:`DistanceField.next_point`: of the headings it
    can reach by turning (the current one plus multiples of ``turn_angle``) it wants the one
    nearest the target direction, which is FORWARD when the target is within ``turn_angle / 2``
    and a turn toward it (LEFT for a counter-clockwise target) otherwise.

    Additions to habitat's rule, all for robustness next to walls and in narrow passages:

    * A forward step must stay on free cells of the grid and bring the field distance down.
      If the wanted heading's step does not, the free step that gets nearest the goal is taken
      instead. The choice depends only on the position and the heading lattice, so turning
      never oscillates, and as every forward step makes progress, positions never cycle.
    * A forward step after which the agent did not move (the environment's collision shapes
      are exact, the grid's cells are not) is not tried again from that pose in the episode.
    * Where no free step makes progress (the entry of a passage one or two cells wide that the
      15 deg headings do not line up with), a small A* search over sequences of free forward
      steps finds a way to a position at least ``2 * forward_step`` nearer the goal, and the
      follower plays it back while the agent's pose is the one the plan expects.

    The follower is therefore stateful (the plan, the refused steps): call :meth:`reset` at the
    start of every episode, and call :meth:`get_next_action` once per step and take the action
    it returns (asking twice at one pose after a FORWARD reads as a refused step).

    Args:
        scene: the house.
        goal_radius: STOP distance in metres (geodesic, strict ``<``).
        turn_angle: the turn action's angle in radians.
        forward_step: the forward action's step in metres.
        radius: the agent radius of the grid.
        lookahead: how far ahead along the geodesic to aim, metres.
        max_expansions: the search budget of one plan (states expanded).
        field_limit: build the goal fields only this far (metres; see :class:`DistanceField`),
            for a follower that heads for near points, as along a reference path.
        keep_heading: walk on while the wanted heading is within this angle (radians) of the
            current one and the step makes progress; 0 (the default) always takes the nearest
            lattice heading, which zigzags along directions between two of them.
    """

    def __init__(
        self,
        scene: Scene,
        goal_radius: float = 0.5,
        turn_angle: float = TURN_ANGLE,
        forward_step: float = FORWARD_STEP,
        radius: float = AGENT_RADIUS,
        lookahead: float = 0.5,
        max_expansions: int = 20000,
        field_limit: float = np.inf,
        keep_heading: float = 0.0,
    ):
        self.scene = scene
        self.field_limit = float(field_limit)
        self.keep_heading = float(keep_heading)
        self.goal_radius = float(goal_radius)
        # A micrometre inside, so that float rounding in the field (a sum of many moves) never
        # stops an agent at a straight-line distance of exactly goal_radius.
        self._stop_radius = self.goal_radius - 1e-6
        self.turn_angle = float(turn_angle)
        self.forward_step = float(forward_step)
        self.radius = float(radius)
        self.lookahead = float(lookahead)
        self.max_expansions = int(max_expansions)
        self.grid = scene.navigability(radius)
        m = int(math.ceil(math.pi / self.turn_angle - 1e-9))
        # Turns of at most half a revolution each way reach every heading worth wanting.
        self._turns = np.arange(-m, m + 1)
        # Headings per revolution, when the turn angle divides it (then headings wrap around).
        n = round(2 * math.pi / self.turn_angle)
        self._per_rev = n if abs(n * self.turn_angle - 2 * math.pi) < 1e-6 else 0
        self._plan: _Plan | None = None
        self._failed: set[tuple[float, float, int, int]] = set()
        # Forward steps the environment refused although the grid allows them (its collision
        # shapes are exact, the grid's cells are not): (x cm, z cm, heading mrad).
        self._blocked: set[tuple[int, int, int]] = set()
        self._last: tuple[np.ndarray, float, tuple[float, ...], int] | None = None
        self._ahead: tuple[bytes, list[DistanceField], np.ndarray] | None = None  # get_next_action_ahead's path
        self._greed = 2.0  # weighted A*: plans a few actions longer, found ~10x faster

    def reset(self) -> None:
        """Forget the plan in progress and what was learnt of the episode (call at its start)."""
        self._plan = None
        self._failed.clear()
        self._blocked.clear()
        self._last = None

    def get_next_action(self, position: npt.ArrayLike, heading: float, goal: npt.ArrayLike) -> int:
        """Return the next action id (0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT).

        Args:
            position: the agent's ``[x, y, z]``.
            heading: radians; 0 looks along ``-z``, positive turns left.
            goal: ``[x, y, z]``.

        Returns:
            The action id. STOP also when the goal is unreachable from ``position``.
        """
        pos = np.asarray(position, dtype=np.float64).reshape(3)
        heading = float(heading)
        goal_key = tuple(np.round(np.asarray(goal, dtype=np.float64).reshape(3), 6).tolist())
        self._note_collision(pos, heading, goal_key)
        action = self._next_action(pos, heading, goal)
        self._last = (pos.copy(), heading, goal_key, action)
        return action

    def get_next_action_path(self, position: npt.ArrayLike, heading: float, nodes: npt.ArrayLike, node_index: int) -> tuple[int, int]:
        """Return the next action along a reference path, and the node to head for after it.

        The node ``nodes[node_index]`` is passed (the index advances) once its geodesic
        distance is below ``goal_radius``, or at once if it is unreachable; the last node is
        never passed, and STOP comes only there.

        Args:
            position: the agent's ``[x, y, z]``.
            heading: radians, as in :meth:`get_next_action`.
            nodes: ``(K, 3)`` reference path points, in order.
            node_index: the node headed for so far (start with 0).

        Returns:
            ``(action, new_node_index)``.
        """
        nodes = np.asarray(nodes, dtype=np.float64).reshape(-1, 3)
        if len(nodes) == 0:
            return STOP, node_index
        pos = np.asarray(position, dtype=np.float64).reshape(3)
        k = min(max(int(node_index), 0), len(nodes) - 1)
        while k < len(nodes) - 1:
            d = distance_field(self.scene, nodes[k], self.radius, self.field_limit).distance(pos)
            if d < self._stop_radius or not np.isfinite(d):
                k += 1
            else:
                break
        return self.get_next_action(pos, heading, nodes[k]), k

    def get_next_action_ahead(self, position: npt.ArrayLike, heading: float, nodes: npt.ArrayLike) -> tuple[int, int]:
        """Return the next action toward the nearest reference-path node ahead, and that node's index: LAW's oracle.

        The rule of LAW's released VLN-CE oracle (Raychaudhuri et al., EMNLP 2021): of the nodes
        farther than ``goal_radius`` from the agent (geodesic) and geodesically nearer the last node
        (the goal) than the agent is, the one nearest the agent; the last node when none is. STOP
        comes only within ``goal_radius`` of the last node. It keeps no node index: an agent that
        strays, or runs ahead of a node it never reached (a DAgger rollout), is led on along the path
        ahead of it, never back. :meth:`get_next_action_path`, which passes the nodes strictly in
        order, is the expert of a path walked from its start.

        Args:
            position: the agent's ``[x, y, z]``.
            heading: radians, as in :meth:`get_next_action`.
            nodes: ``(K, 3)`` reference path points, in order; the last is the goal.

        Returns:
            ``(action, node_index)``.
        """
        nodes = np.asarray(nodes, dtype=np.float64).reshape(-1, 3)
        if len(nodes) == 0:
            return STOP, 0
        pos = np.asarray(position, dtype=np.float64).reshape(3)
        last = len(nodes) - 1
        key = nodes.tobytes()
        if self._ahead is None or self._ahead[0] != key:  # the nodes' fields and their distances to the goal, once a path
            fields = [distance_field(self.scene, q, self.radius) for q in nodes]
            self._ahead = (key, fields, np.asarray(fields[last].distance(nodes), dtype=np.float64).reshape(-1))
        _, fields, node_to_goal = self._ahead
        near = distances(fields, pos)  # the agent's distance to every node; the last is its distance to the goal
        ahead = node_to_goal < near[last]
        # Unreachable nodes (infinite distance) are never picked.
        ok = ahead & (near > self._stop_radius) & np.isfinite(near)
        k = int(np.flatnonzero(ok)[np.argmin(near[ok])]) if ok.any() else last
        action = self.get_next_action(pos, heading, nodes[k])
        while action == STOP and k < last:  # reached (or cut off from) the node picked: the next one
            k += 1
            action = self.get_next_action(pos, heading, nodes[k])
        return action, k

    # -----------------------------------------------------------------------------------------
    # Internals
    # -----------------------------------------------------------------------------------------
    def _next_action(self, pos: np.ndarray, heading: float, goal: npt.ArrayLike) -> int:
        field = distance_field(self.scene, goal, self.radius, self.field_limit)
        d = float(field.distance(pos))
        if d < self._stop_radius or not np.isfinite(d):
            self._plan = None
            return STOP
        if self._plan is not None:
            action = self._plan.next(field, pos, heading)
            if action is not None:
                return action
            self._plan = None
        return self._steer(field, pos, heading, d)

    @staticmethod
    def _step_key(xz: np.ndarray, heading: float) -> tuple[int, int, int]:
        return (round(xz[0] / 0.01), round(xz[1] / 0.01), round(float(wrap_angle(heading)) * 1000))

    def _note_collision(self, pos: np.ndarray, heading: float, goal_key: tuple[float, ...]) -> None:
        """Remember the last forward step as blocked if it left the agent (almost) in place."""
        if self._last is None:
            return
        last_pos, last_heading, last_goal, last_action = self._last
        moved = math.hypot(pos[0] - last_pos[0], pos[2] - last_pos[2])
        same = last_goal == goal_key and abs(wrap_angle(heading - last_heading)) < 1e-6
        if same and last_action == MOVE_FORWARD and moved < 0.2 * self.forward_step:
            if len(self._blocked) > 10_000:
                self._blocked.clear()
            self._blocked.add(self._step_key(last_pos[[0, 2]], last_heading))

    def _unblocked(self, xz: np.ndarray, headings: np.ndarray) -> np.ndarray:
        if not self._blocked:
            return np.ones(len(headings), dtype=bool)
        return np.array([self._step_key(xz, h) not in self._blocked for h in headings])

    def _steps(self, field: DistanceField, xz: np.ndarray, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the ends ``(n, 2)`` of forward steps, whether they are free, and their distances."""
        ends = np.stack([xz[0] - self.forward_step * np.sin(headings), xz[1] - self.forward_step * np.cos(headings)], axis=1)
        free = segments_free(self.grid, xz, ends)
        d_end = field.distance_xz(ends)
        return ends, free, d_end

    def _turn_count(self, k: int) -> int:
        """Return the signed number of turns (positive: left) that changes the heading by ``k``."""
        if self._per_rev:
            n = self._per_rev
            k = (k + n // 2) % n - n // 2
        return k

    def _steer(self, field: DistanceField, pos: np.ndarray, heading: float, d0: float) -> int:
        target = field.next_point(pos, self.lookahead)
        dx, dz = target[0] - pos[0], target[2] - pos[2]
        # forward = (-sin t, -cos t), so the heading that looks at (dx, dz) is atan2(-dx, -dz).
        rel = float(wrap_angle(math.atan2(-dx, -dz) - heading)) if math.hypot(dx, dz) > 1e-9 else 0.0
        turns = self._turns
        # Nearest heading to the target first; ties go to the smaller turn, then to the left.
        gap = np.abs(wrap_angles(turns * self.turn_angle - rel))
        order = turns[np.lexsort((-turns, np.abs(turns), np.round(gap, 9)))]
        headings = heading + order * self.turn_angle
        _, free, d_end = self._steps(field, pos[[0, 2]], headings)
        free &= self._unblocked(pos[[0, 2]], headings)
        better = free & (d_end < d0 - 1e-6)
        ahead = np.flatnonzero(order == 0)
        if abs(rel) < self.keep_heading and len(ahead) and better[ahead[0]]:
            k = 0  # near enough the wanted heading: walk on rather than zigzag on the turn lattice
        elif better[0]:
            k = int(order[0])
        elif better.any():
            # The wanted step is blocked or gains nothing: take the free step that gets nearest
            # the goal, so that every step makes progress.
            k = int(order[np.argmin(np.where(better, d_end, np.inf))])
        else:
            # Remember where a search failed, so that the fallback does not search again.
            key = (round(field.goal[0], 3), round(field.goal[2], 3), round(pos[0] / 0.01), round(pos[2] / 0.01))
            plan = None if key in self._failed else self._search(field, pos, heading, d0 - 2 * self.forward_step)
            if plan is None:
                if len(self._failed) > 10_000:
                    self._failed.clear()
                self._failed.add(key)
            else:
                self._plan = plan
                action = plan.next(field, pos, heading)
                if action is not None:
                    return action
            self._plan = None
            # No way found: habitat's rule, with the nearest free heading.
            k = int(order[np.argmax(free)]) if free.any() else int(order[0])
        if k == 0:
            return MOVE_FORWARD
        return TURN_LEFT if k > 0 else TURN_RIGHT

    def _search(self, field: DistanceField, pos: np.ndarray, heading: float, d_target: float) -> _Plan | None:
        """A* over free forward steps toward a position with field distance ``<= d_target``.

        A state is a position (merged on a 1 cm lattice) and the heading it was reached with;
        a move turns to any lattice heading and steps forward, and costs one action per turn
        plus one for the step. The heuristic is the remaining distance in steps.
        """
        d_target = max(d_target, self._stop_radius - 1e-6)
        ks = self._turns if not self._per_rev else np.arange(self._per_rev)
        headings = heading + ks * self.turn_angle
        start = pos[[0, 2]].astype(np.float64)
        cells = 0.01
        # nodes[n] = (parent, heading index into ks, xz)
        nodes: list[tuple[int, int, np.ndarray]] = [(-1, int(np.nonzero(ks == 0)[0][0]), start)]
        heap: list[tuple[float, int, float]] = [(0.0, 0, 0.0)]
        seen: set[tuple[int, int]] = set()
        expansions = 0
        while heap and expansions < self.max_expansions:
            _, n, g = heapq.heappop(heap)
            parent, hk, xz = nodes[n]
            key = (round(xz[0] / cells), round(xz[1] / cells))
            if key in seen:
                continue
            seen.add(key)
            if n > 0 and field.distance_xz(xz[None])[0] <= d_target:
                return self._make_plan(field, nodes, n, ks, heading, pos)
            expansions += 1
            ends, free, d_end = self._steps(field, xz, headings)
            if n == 0:
                free &= self._unblocked(xz, headings)
            for c in np.nonzero(free & np.isfinite(d_end))[0]:
                end = ends[c]
                if (round(end[0] / cells), round(end[1] / cells)) in seen:
                    continue
                g2 = g + 1 + abs(self._turn_count(int(ks[c]) - int(ks[hk])))
                h = self._greed * max(float(d_end[c]) - d_target, 0.0) / self.forward_step
                nodes.append((n, int(c), end))
                heapq.heappush(heap, (g2 + h, len(nodes) - 1, g2))
        return None

    def _make_plan(
        self, field: DistanceField, nodes: list[tuple[int, int, np.ndarray]], n: int, ks: np.ndarray, heading: float, pos: np.ndarray
    ) -> _Plan:
        chain = []
        while n > 0:
            parent, hk, _ = nodes[n]
            chain.append(hk)
            n = parent
        chain.reverse()
        actions: list[int] = []
        cur = 0
        for hk in chain:
            t = self._turn_count(int(ks[hk]) - cur)
            actions += [TURN_LEFT if t > 0 else TURN_RIGHT] * abs(t)
            actions.append(MOVE_FORWARD)
            cur = int(ks[hk])
        return _Plan(field, actions, pos[[0, 2]].copy(), heading, self.turn_angle, self.forward_step)


@dataclass
class _Plan:
    """Actions found by :meth:`ShortestPathFollower._search`, with the pose each one expects."""

    field: DistanceField  # the goal's field it was planned on
    actions: list[int]
    xz: np.ndarray
    heading: float
    turn_angle: float
    forward_step: float

    def next(self, field: DistanceField, pos: np.ndarray, heading: float) -> int | None:
        """Return the next action if goal and pose are the expected ones, else None (plan void)."""
        if not self.actions or field is not self.field:
            return None
        if math.hypot(pos[0] - self.xz[0], pos[2] - self.xz[1]) > 1e-4 or abs(wrap_angle(heading - self.heading)) > 1e-4:
            return None
        action = self.actions.pop(0)
        if action == TURN_LEFT:
            self.heading += self.turn_angle
        elif action == TURN_RIGHT:
            self.heading -= self.turn_angle
        else:
            self.xz = self.xz + self.forward_step * np.array([-math.sin(self.heading), -math.cos(self.heading)])
        return action
