"""The oracles that teach the agents, and how often they act during training.

- Waypoint agents (BG-CMA, Graph-CMA): :func:`waypoint_oracle`, BG-CMA's: STOP within 1.5 m of
  the goal (geodesic), else the candidate whose end point is geodesically closest to the goal; the
  end point is the straight move cut at its first contact by the collision kernel. The oracle
  acts with probability :func:`schedule_beta` (schedule sampling).
- Low-level agents (CMA, LAW and their +ERG): :class:`FollowerOracle`, the shortest-path follower
  to the goal (CMA) or toward the reference path's nearest node ahead (LAW's released oracle); VLN-CE's inflection-weighted
  cross-entropy (:func:`inflection_weights`) and DAgger's :func:`dagger_beta`.
"""

from __future__ import annotations

import numpy as np

from tinav.agent.candidates import Candidates
from tinav.envs.view import Privileged
from tinav.nav import RouteFollower, ShortestPathFollower

ORACLE_STOP_DISTANCE = 1.5
INFLECTION_WEIGHT = 3.2


def waypoint_oracle(view: Privileged, rows: np.ndarray, cands: Candidates) -> np.ndarray:
    """BG-CMA's oracle action per row: a candidate index, or ``K`` for STOP.

    Every row's candidate moves are cut by the collision kernel in one launch.
    """
    k = cands.mask.shape[1]
    out = np.full(len(rows), k, dtype=np.int64)
    asked = [
        i for i, r in enumerate(rows) if view.field[r] is not None and view.distance[r] >= ORACLE_STOP_DISTANCE and cands.mask[i].any()
    ]
    if asked:
        d = candidate_goal_distances(view, rows, cands, asked)[asked]
        d = np.where(cands.mask[asked], np.minimum(d, np.finfo(np.float64).max), np.inf)  # a valid candidate beats an invalid one
        out[asked] = np.argmin(d, axis=1)
    return out


def candidate_goal_distances(view: Privileged, rows: np.ndarray, cands: Candidates, asked=None) -> np.ndarray:
    """``(len(rows), K)`` geodesic distances to the goal of each candidate's end point (inf: no candidate, or a row not asked).

    The end point is the straight move cut at its first contact by the collision kernel, all rows in one launch.

    Args:
        view: the env's :class:`~tinav.envs.view.Privileged` view (poses, houses, goal fields, collision geometry).
        rows: the env rows of the candidates.
        cands: their candidates (``heading``, ``distance``, ``mask``: ``(len(rows), K)``).
        asked: the indices into ``rows`` to compute (default: every row with a goal field).
    """
    k = cands.mask.shape[1]
    out = np.full((len(rows), k), np.inf)
    if asked is None:
        asked = [i for i, r in enumerate(rows) if view.field[r] is not None]
    pairs = [(i, j) for i in asked for j in np.flatnonzero(cands.mask[i])]
    if not pairs:
        return out
    ii, jj = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    rr = np.asarray(rows)[ii]
    h = view.heading[rr] + cands.heading[ii, jj]
    move = np.stack([-np.sin(h) * cands.distance[ii, jj], -np.cos(h) * cands.distance[ii, jj]], axis=1)
    start = view.position[rr][:, [0, 2]]
    toi = view.first_contact(rr, start, move)
    ends = start + toi[:, None] * move
    for i in asked:
        sel = ii == i
        if sel.any():
            out[i, jj[sel]] = view.field[rows[i]].distance(np.stack([ends[sel, 0], np.zeros(sel.sum()), ends[sel, 1]], axis=1))
    return out


def schedule_beta(epoch: int) -> float:
    """BG-CMA's schedule sampling: the oracle acts with probability ``0.75 ** (epoch // 5 + 1)``."""
    return 0.75 ** (epoch // 5 + 1)


def dagger_beta(epoch: int, p: float = 0.75) -> float:
    """VLN-CE's DAgger mixture ``β = p^epoch``: the probability that the oracle acts."""
    return p**epoch


def inflection_weights(oracle: np.ndarray, previous: np.ndarray, coefficient: float = INFLECTION_WEIGHT) -> np.ndarray:
    """Per-row loss weights: ``coefficient`` where the oracle action changed (or an episode starts, ``previous < 0``), else 1."""
    return np.where((oracle != previous) | (previous < 0), coefficient, 1.0)


class FollowerOracle:
    """VLN-CE's oracle for N rows: one shortest-path follower per row, renewed at each episode start.

    Args:
        goal_radius: the follower's STOP radius (VLN-CE: 0.5 m).
        along_path: LAW's oracle: head for the reference path's nearest node ahead of the agent
            (:meth:`ShortestPathFollower.get_next_action_ahead`; STOP only at the last). It keeps
            no node index, so a DAgger rollout that strays is taught to go on, not back.
    """

    def __init__(self, goal_radius: float = 0.5, along_path: bool = False):
        self.goal_radius = goal_radius
        self.along_path = along_path
        self.followers: dict[int, object] = {}

    def __call__(self, view: Privileged, rows: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """The oracle action of each row (STOP for rows without a goal)."""
        out = np.zeros(len(rows), dtype=np.int64)
        for i, r in enumerate(rows):
            r = int(r)
            ep = view.episode[r]
            if ep is None or ep.goal_position is None:
                continue
            if fresh[i] or r not in self.followers or self.followers[r].scene is not view.scene[r]:
                building = view.scene[r].multifloor  # a building's oracle walks its route through the stairs
                self.followers[r] = (RouteFollower if building else ShortestPathFollower)(view.scene[r], goal_radius=self.goal_radius)
            f = self.followers[r]
            if isinstance(f, RouteFollower):
                out[i] = f.get_next_action(view.position[r], float(view.heading[r]), ep.goal_position)
            elif self.along_path and ep.reference_path is not None and len(ep.reference_path):
                out[i], _ = f.get_next_action_ahead(view.position[r], float(view.heading[r]), ep.reference_path)
            else:
                out[i] = f.get_next_action(view.position[r], float(view.heading[r]), ep.goal_position)
        return out
