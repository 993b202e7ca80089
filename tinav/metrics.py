"""VLN-CE episode metrics: TL, NE, nDTW, SDTW, OSR, SR and SPL.

The definitions follow VLN-CE (``habitat_extensions/measures.py`` in
jacobkrantz/VLN-CE) together with habitat-lab's ``Success``, ``SPL`` and
``DistanceToGoal`` measures:

* **TL** (``trajectory_length``): the sum of the Euclidean displacements
  between consecutive agent positions, the reset position included.
* **NE** (``navigation_error``): the geodesic distance from the final agent
  position to the goal.
* **SR** (``success``): 1 if the agent called STOP and ``NE < success_distance``
  (strict, 3.0 m by default), otherwise 0.
* **OSR** (``oracle_success``): 1 if the geodesic distance to the goal was
  ``< success_distance`` at any recorded position, the reset position
  included, otherwise 0.
* **SPL** (``spl``): ``success * d_start / max(d_start, TL)`` where
  ``d_start`` is the geodesic distance from the start to the goal.
* **nDTW** (``ndtw``): ``exp(-DTW(agent, gt) / (len(gt) * success_distance))``
  with Euclidean point distance; a position equal to the previously kept one
  is skipped, as VLN-CE only appends a position when it differs from the
  last one appended.
* **SDTW** (``sdtw``): ``success * nDTW``.

Positions are 3-vectors ``[x, y, z]`` in the Habitat frame (y up) and all
point distances are full 3-D Euclidean distances.

Differences from VLN-CE, all deliberate:

* DTW is the exact ``O(n*m)`` dynamic programme (see :func:`dtw`). VLN-CE
  defaults to ``fastdtw``, an approximation that can over-estimate the DTW
  cost, so our nDTW can be slightly higher than VLN-CE's on long paths.
* An unreachable goal (the injected geodesic function returns ``inf``, or
  ``nan``, which is treated as ``inf``) gives ``NE = inf`` and ``SR = 0``.
* SPL edge cases that habitat leaves undefined: ``d_start == TL == 0`` with
  success gives ``SPL = 1`` (the empty path is the shortest one), and a
  non-finite ``d_start`` gives ``SPL = 0``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

GeodesicFn = Callable[[np.ndarray, np.ndarray], float]
"""``(a, b) -> metres``; may return ``np.inf`` when ``b`` is unreachable."""

METRIC_KEYS: tuple[str, ...] = (
    "trajectory_length",
    "navigation_error",
    "ndtw",
    "sdtw",
    "oracle_success",
    "success",
    "spl",
)
"""The keys of :meth:`EpisodeMetrics.compute`, in reporting order."""

SHORT_NAMES: dict[str, str] = {
    "trajectory_length": "TL",
    "navigation_error": "NE",
    "ndtw": "nDTW",
    "sdtw": "SDTW",
    "oracle_success": "OSR",
    "success": "SR",
    "spl": "SPL",
}
"""The usual paper abbreviation of each metric key."""


def _as_points(points: npt.ArrayLike, name: str) -> np.ndarray:
    """Converts ``points`` to a float ``(n, d)`` array.

    Args:
        points: A sequence of points.
        name: The argument name, for error messages.

    Returns:
        A float64 array of shape ``(n, d)``.

    Raises:
        ValueError: If ``points`` is not two-dimensional.
    """
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"{name} must have shape (n, d), got {arr.shape}")
    return arr


def _as_position(position: npt.ArrayLike, name: str) -> np.ndarray:
    """Copies one position to a float ``(3,)`` array.

    Args:
        position: A 3-vector ``[x, y, z]``.
        name: The argument name, for error messages.

    Returns:
        A new float64 array of shape ``(3,)``.

    Raises:
        ValueError: If ``position`` is not a 3-vector.
    """
    arr = np.array(position, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    return arr


def _dist(value: float) -> float:
    """Normalises a geodesic distance: ``nan`` (unreachable) becomes ``inf``.

    Args:
        value: A distance as returned by a :data:`GeodesicFn`.

    Returns:
        The distance as a Python float, ``inf`` if it was ``nan``.
    """
    d = float(value)
    return math.inf if math.isnan(d) else d


def trajectory_length(positions: npt.ArrayLike) -> float:
    """Returns the summed Euclidean length of a polyline.

    Args:
        positions: Consecutive positions, shape ``(n, 3)``.

    Returns:
        ``sum_i ||p[i+1] - p[i]||``; ``0.0`` for fewer than two positions.
    """
    p = _as_points(positions, "positions")
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def dtw(a: npt.ArrayLike, b: npt.ArrayLike) -> float:
    """Returns the exact dynamic-time-warping cost between two point sequences.

    The classic recurrence with Euclidean point cost
    ``D[i, j] = ||a_i - b_j|| + min(D[i-1, j], D[i, j-1], D[i-1, j-1])``,
    ``D[0, 0] = ||a_0 - b_0||``, evaluated in full (``O(n*m)`` time and
    memory). Cells on one anti-diagonal ``i + j = k`` depend only on the two
    previous anti-diagonals, so each anti-diagonal is one vectorised numpy
    step; the arithmetic per cell is the same as the naive loop's.

    VLN-CE uses ``fastdtw`` (an approximation); this function is exact.

    Args:
        a: First sequence, shape ``(n, d)``.
        b: Second sequence, shape ``(m, d)``.

    Returns:
        The DTW cost ``D[n-1, m-1]``.

    Raises:
        ValueError: If either sequence is empty or their widths differ.
    """
    pa = _as_points(a, "a")
    pb = _as_points(b, "b")
    n, m = len(pa), len(pb)
    if n == 0 or m == 0:
        raise ValueError("dtw needs two non-empty sequences")
    if pa.shape[1] != pb.shape[1]:
        raise ValueError(f"dimension mismatch: {pa.shape} vs {pb.shape}")
    cost = np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=-1)
    # acc[i + 1, j + 1] is D[i, j]; row 0 and column 0 are an inf border,
    # except acc[0, 0] = 0 which seeds D[0, 0] = cost[0, 0].
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for k in range(2, n + m + 1):  # k = (i + 1) + (j + 1)
        i = np.arange(max(1, k - m), min(n, k - 1) + 1)
        j = k - i
        best = np.minimum(np.minimum(acc[i - 1, j], acc[i, j - 1]), acc[i - 1, j - 1])
        acc[i, j] = cost[i - 1, j - 1] + best
    return float(acc[n, m])


def _dedup_consecutive(points: np.ndarray) -> np.ndarray:
    """Drops each point exactly equal to the point before it.

    Args:
        points: Array of shape ``(n, d)``.

    Returns:
        The points with consecutive exact repeats removed.
    """
    if len(points) < 2:
        return points
    keep = np.ones(len(points), dtype=bool)
    keep[1:] = np.any(points[1:] != points[:-1], axis=1)
    return points[keep]


def ndtw(
    agent_positions: npt.ArrayLike,
    gt_positions: npt.ArrayLike,
    success_distance: float = 3.0,
) -> float:
    """Returns normalised DTW between the agent path and the reference path.

    ``exp(-DTW(agent, gt) / (len(gt) * success_distance))``. Consecutive
    repeats of an agent position are dropped first, as VLN-CE does (it only
    appends a position that differs from the last one appended), so standing
    still or bumping into a wall does not change the value. The reference
    path is used as given.

    Args:
        agent_positions: Agent positions, shape ``(n, 3)``, reset first.
        gt_positions: Expert per-step locations, shape ``(m, 3)``.
        success_distance: The normalising threshold in metres.

    Returns:
        nDTW in ``(0, 1]``; ``1.0`` for identical paths.

    Raises:
        ValueError: If either path is empty.
    """
    agent = _dedup_consecutive(_as_points(agent_positions, "agent_positions"))
    gt = _as_points(gt_positions, "gt_positions")
    cost = dtw(agent, gt)
    return float(np.exp(-cost / (len(gt) * success_distance)))


class EpisodeMetrics:
    """Accumulates one episode's VLN-CE metrics, habitat ``Measure`` style.

    Call :meth:`reset` with the reset pose, :meth:`update` after every
    environment step (STOP included, if it is a step), then :meth:`compute`.

    Example:
        >>> m = EpisodeMetrics(lambda a, b: float(np.linalg.norm(a - b)))
        >>> m.reset([0, 0, 0], [5, 0, 0], None)
        >>> m.update([4, 0, 0])
        >>> m.compute(called_stop=True)["success"]
        1.0
    """

    def __init__(self, geodesic: GeodesicFn, success_distance: float = 3.0) -> None:
        """Initialises the accumulator.

        Args:
            geodesic: Geodesic distance function ``(a, b) -> metres``; it may
                return ``inf`` for an unreachable pair.
            success_distance: Success / oracle-success / nDTW threshold in
                metres (strict ``<``).
        """
        self.geodesic = geodesic
        self.success_distance = float(success_distance)
        self._goal: np.ndarray | None = None
        self._gt: np.ndarray | None = None
        self._positions: list[np.ndarray] = []
        self._distances: list[float] = []
        self._d_start = math.nan

    def reset(
        self,
        start_position: npt.ArrayLike,
        goal_position: npt.ArrayLike,
        gt_locations: np.ndarray | None,
    ) -> None:
        """Starts a new episode at the reset position.

        Args:
            start_position: The agent position after reset, ``[x, y, z]``.
            goal_position: The goal position, ``[x, y, z]``.
            gt_locations: The expert's per-step locations, shape ``(m, 3)``,
                or ``None`` when unknown (nDTW and SDTW are then ``nan``).

        Raises:
            ValueError: If a position is not a 3-vector or ``gt_locations``
                is empty.
        """
        start = _as_position(start_position, "start_position")
        self._goal = _as_position(goal_position, "goal_position")
        if gt_locations is None:
            self._gt = None
        else:
            self._gt = _as_points(gt_locations, "gt_locations").copy()
            if len(self._gt) == 0:
                raise ValueError("gt_locations must not be empty")
        self._positions = []
        self._distances = []
        self._record(start)
        self._d_start = self._distances[0]

    def update(self, position: npt.ArrayLike) -> None:
        """Records the agent position after one environment step.

        Args:
            position: The agent position, ``[x, y, z]``.

        Raises:
            RuntimeError: If :meth:`reset` has not been called.
            ValueError: If ``position`` is not a 3-vector.
        """
        if self._goal is None:
            raise RuntimeError("EpisodeMetrics.update called before reset")
        self._record(_as_position(position, "position"))

    def update_many(self, positions: npt.ArrayLike, distances: npt.ArrayLike) -> None:
        """Records several steps' positions whose geodesic distances to the goal are already known.

        The same as :meth:`update` for each position in turn, when ``distances`` are what the
        geodesic function gives; the env computes them in one batched query per waypoint move.

        Args:
            positions: ``(k, 3)`` agent positions, in step order.
            distances: ``(k,)`` their geodesic distances to the goal, metres.
        """
        if self._goal is None:
            raise RuntimeError("EpisodeMetrics.update_many called before reset")
        pts = _as_points(positions, "positions")
        d = np.asarray(distances, dtype=np.float64).reshape(-1)
        if len(d) != len(pts):
            raise ValueError(f"update_many: {len(pts)} positions but {len(d)} distances")
        self._positions.extend(p.copy() for p in pts)
        self._distances.extend(_dist(v) for v in d)

    def _record(self, position: np.ndarray) -> None:
        """Stores a position and its geodesic distance to the goal.

        Args:
            position: A float ``(3,)`` array owned by this object.
        """
        assert self._goal is not None
        self._positions.append(position)
        self._distances.append(_dist(self.geodesic(position, self._goal)))

    @property
    def positions(self) -> np.ndarray:
        """All recorded positions, reset first, shape ``(n, 3)``."""
        return np.array(self._positions, dtype=np.float64).reshape(-1, 3)

    def compute(self, called_stop: bool) -> dict[str, float]:
        """Returns the episode's metrics.

        Args:
            called_stop: Whether the agent ended the episode with STOP
                (rather than, e.g., running out of steps).

        Returns:
            A dict with the :data:`METRIC_KEYS`, all floats; ``success`` and
            ``oracle_success`` are ``0.0`` or ``1.0``; ``ndtw`` and ``sdtw``
            are ``nan`` when no ``gt_locations`` were given.

        Raises:
            RuntimeError: If :meth:`reset` has not been called.
        """
        if self._goal is None:
            raise RuntimeError("EpisodeMetrics.compute called before reset")
        positions = self.positions
        tl = trajectory_length(positions)
        ne = self._distances[-1]
        sd = self.success_distance
        success = 1.0 if (called_stop and ne < sd) else 0.0
        oracle = 1.0 if min(self._distances) < sd else 0.0
        d_start = self._d_start
        if success == 0.0 or not math.isfinite(d_start):
            spl = 0.0
        elif max(d_start, tl) == 0.0:
            spl = success
        else:
            spl = success * d_start / max(d_start, tl)
        if self._gt is None:
            nd = math.nan
        else:
            nd = ndtw(positions, self._gt, sd)
        return {
            "trajectory_length": tl,
            "navigation_error": ne,
            "ndtw": nd,
            "sdtw": success * nd,
            "oracle_success": oracle,
            "success": success,
            "spl": spl,
        }


def aggregate(rows: list[dict[str, float]]) -> dict[str, float]:
    """Averages per-episode metrics.

    Args:
        rows: Outputs of :meth:`EpisodeMetrics.compute`, one per episode. A
            missing key counts as ``nan``.

    Returns:
        The mean of each of the :data:`METRIC_KEYS` over the episodes where
        it is not ``nan`` (``nan`` if there is none; an ``inf`` NE makes the
        NE mean ``inf``), plus ``"episodes"``: the number of rows.
    """
    out: dict[str, float] = {}
    for key in METRIC_KEYS:
        vals = [float(r.get(key, math.nan)) for r in rows]
        vals = [v for v in vals if not math.isnan(v)]
        out[key] = sum(vals) / len(vals) if vals else math.nan
    out["episodes"] = len(rows)
    return out
