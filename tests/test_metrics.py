"""Tests for tinav.metrics on hand-computed paths."""

from __future__ import annotations

import math
import sys
from functools import cache

import numpy as np
import pytest

from tinav.metrics import (
    METRIC_KEYS,
    SHORT_NAMES,
    EpisodeMetrics,
    aggregate,
    dtw,
    ndtw,
    trajectory_length,
)


def euclid(a: np.ndarray, b: np.ndarray) -> float:
    """Euclidean stand-in for the simulator's geodesic distance."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)))


def xs(*values: float) -> np.ndarray:
    """Points on the x axis, shape (n, 3)."""
    return np.array([[v, 0.0, 0.0] for v in values])


def naive_dtw(a: np.ndarray, b: np.ndarray) -> float:
    """Textbook recursive DTW in pure Python (memoised), for cross-checks."""
    pa = [tuple(map(float, p)) for p in a]
    pb = [tuple(map(float, p)) for p in b]

    @cache
    def d(i: int, j: int) -> float:
        c = math.dist(pa[i], pb[j])
        if i == 0 and j == 0:
            return c
        prev = []
        if i > 0:
            prev.append(d(i - 1, j))
        if j > 0:
            prev.append(d(i, j - 1))
        if i > 0 and j > 0:
            prev.append(d(i - 1, j - 1))
        return c + min(prev)

    return d(len(pa) - 1, len(pb) - 1)


def run_episode(
    path: np.ndarray,
    goal: list[float],
    called_stop: bool,
    gt: np.ndarray | None = None,
    success_distance: float = 3.0,
) -> dict[str, float]:
    """Resets at path[0], updates with path[1:], and computes."""
    m = EpisodeMetrics(euclid, success_distance=success_distance)
    m.reset(path[0], goal, gt)
    for p in path[1:]:
        m.update(p)
    return m.compute(called_stop=called_stop)


# --- trajectory length -------------------------------------------------------


def test_trajectory_length_3_4_5():
    """TL sums the legs of a 3-4 path (7), and a 3-4-5 diagonal is 5."""
    # (0,0,0) -> (3,0,0) -> (3,0,4): legs 3 and 4 -> TL 7 (not the chord 5).
    path = np.array([[0, 0, 0], [3, 0, 0], [3, 0, 4]], dtype=float)
    assert trajectory_length(path) == pytest.approx(7.0)
    # One 3-4-5 diagonal leg in the x/z plane: length 5.
    assert trajectory_length(np.array([[0, 0, 0], [3, 0, 4]])) == pytest.approx(5.0)


def test_trajectory_length_uses_full_3d_distance():
    """The vertical (y) component counts in TL."""
    # y (up) counts too: (0,0,0) -> (0,3,4) is 5 m.
    assert trajectory_length(np.array([[0, 0, 0], [0, 3, 4]])) == pytest.approx(5.0)


def test_trajectory_length_short_paths_are_zero():
    """Empty and single-point paths have zero length."""
    assert trajectory_length(np.zeros((0, 3))) == 0.0
    assert trajectory_length(np.array([[1.0, 2.0, 3.0]])) == 0.0


# --- DTW ---------------------------------------------------------------------


def test_dtw_hand_worked():
    """DTW of a tiny x-axis case matches the hand-filled DP table."""
    # a = [0, 1, 2], b = [0, 2] on the x axis.
    # Point costs c[i][j] = |a_i - b_j|:
    #            b0=0  b1=2
    #   a0=0      0     2
    #   a1=1      1     1
    #   a2=2      2     0
    # Accumulated D[i][j] = c[i][j] + min(D[i-1][j], D[i][j-1], D[i-1][j-1]):
    #            b0    b1
    #   a0        0     2          (0; 0+2)
    #   a1        1     1          (1+0; 1+min(2,1,0))
    #   a2        3     1          (2+1; 0+min(1,3,1))
    # DTW = D[2][1] = 1.
    assert dtw(xs(0, 1, 2), xs(0, 2)) == pytest.approx(1.0)
    # DTW is symmetric in its arguments.
    assert dtw(xs(0, 2), xs(0, 1, 2)) == pytest.approx(1.0)


def test_dtw_single_points_and_offset_paths():
    """DTW of single points and of parallel offset paths."""
    assert dtw(xs(0), xs(3)) == pytest.approx(3.0)
    # Parallel paths 1 m apart, same sampling: diagonal alignment, 3 * 1.
    a = xs(0, 1, 2)
    b = a + np.array([0.0, 0.0, 1.0])
    assert dtw(a, b) == pytest.approx(3.0)
    # One point against three: every b point pairs with it: 1 + 0 + 1.
    assert dtw(xs(1), xs(0, 1, 2)) == pytest.approx(2.0)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_dtw_matches_naive_recursion(seed):
    """The vectorised DP equals a naive recursive DTW on random inputs."""
    rng = np.random.default_rng(seed)
    n, m = rng.integers(1, 25, size=2)
    a = rng.normal(size=(n, 3)) * 3.0
    b = rng.normal(size=(m, 3)) * 3.0
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 10 * (n + m) + 100))
    try:
        expected = naive_dtw(a, b)
    finally:
        sys.setrecursionlimit(old)
    assert dtw(a, b) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_dtw_rejects_empty():
    """DTW of an empty sequence is an error."""
    with pytest.raises(ValueError):
        dtw(np.zeros((0, 3)), xs(0))


# --- nDTW --------------------------------------------------------------------


def test_ndtw_identical_paths_is_one():
    """Identical agent and reference paths give nDTW 1."""
    path = np.array([[0, 0, 0], [1, 0, 0], [1, 0.5, 2], [4, 0, 2]], dtype=float)
    assert ndtw(path, path) == pytest.approx(1.0)


def test_ndtw_hand_value():
    """The hand-worked case gives exp(-DTW / (len(gt) * threshold))."""
    # DTW = 1 (see test_dtw_hand_worked), len(gt) = 2, threshold 3:
    # exp(-1 / (2 * 3)).
    assert ndtw(xs(0, 1, 2), xs(0, 2)) == pytest.approx(math.exp(-1.0 / 6.0))
    # The threshold is a parameter: exp(-1 / (2 * 1)).
    assert ndtw(xs(0, 1, 2), xs(0, 2), success_distance=1.0) == pytest.approx(math.exp(-0.5))


def test_ndtw_dedups_consecutive_repeats():
    """Consecutive repeated agent positions do not change nDTW."""
    gt = xs(0, 2)
    # Without dedup each extra 1 would pay min(|1-0|, |1-2|) = 1 again
    # (raw DTW 3 instead of 1); with dedup repeats never change the value.
    base = ndtw(xs(0, 1, 2), gt)
    stuck = ndtw(xs(0, 0, 1, 1, 1, 2, 2), gt)
    assert stuck == pytest.approx(base)
    # Sanity: the raw DTW of the repeated path is larger, so dedup mattered.
    assert dtw(xs(0, 0, 1, 1, 1, 2, 2), gt) > dtw(xs(0, 1, 2), gt)


def test_ndtw_keeps_every_forward_step():
    """A 0.25 m MOVE_FORWARD is a move like any other: only exact repeats are dropped, never short steps."""
    # Agent 0, 0.25, 0.5 against gt 0, 0.5: the warping path pairs 0-0 (0), 0.25-0.5 (0.25) and 0.5-0.5 (0),
    # so DTW = 0.25 and nDTW = exp(-0.25 / (2 * 3)). Dropping the 0.25 m steps would leave the agent at 0 (DTW 0.5).
    assert dtw(xs(0, 0.25, 0.5), xs(0, 0.5)) == pytest.approx(0.25)
    assert ndtw(xs(0, 0.25, 0.5), xs(0, 0.5)) == pytest.approx(math.exp(-0.25 / 6.0))
    assert ndtw(xs(0, 0.25, 0.25, 0.5, 0.5), xs(0, 0.5)) == pytest.approx(math.exp(-0.25 / 6.0))
    # A 1 cm step is kept too: the path equals its reference (dropping the step would cost 0.01, nDTW exp(-0.01 / 6)).
    assert ndtw(xs(0, 0.01), xs(0, 0.01)) == 1.0


def test_ndtw_keeps_non_consecutive_revisits():
    """Only consecutive repeats are dropped, not revisits."""
    # Going 0 -> 1 -> 0 -> 1 revisits points, which is not a consecutive
    # repeat, so it must cost more than 0 -> 1.
    gt = xs(0, 1)
    assert ndtw(xs(0, 1, 0, 1), gt) < ndtw(xs(0, 1), gt)


# --- EpisodeMetrics ----------------------------------------------------------


def test_keys_and_short_names():
    """Metric keys and their short names, in reporting order."""
    assert METRIC_KEYS == (
        "trajectory_length",
        "navigation_error",
        "ndtw",
        "sdtw",
        "oracle_success",
        "success",
        "spl",
    )
    assert [SHORT_NAMES[k] for k in METRIC_KEYS] == [
        "TL",
        "NE",
        "nDTW",
        "SDTW",
        "OSR",
        "SR",
        "SPL",
    ]


def test_straight_success_episode():
    """A straight successful episode gives the hand-computed metrics."""
    # Start at 0, goal at 10, walk to 8: d_start = 10, TL = 8, NE = 2.
    path = xs(0, 2, 4, 6, 8)
    gt = xs(0, 5, 10)
    r = run_episode(path, [10, 0, 0], called_stop=True, gt=gt)
    assert set(r) == set(METRIC_KEYS)
    assert r["trajectory_length"] == pytest.approx(8.0)
    assert r["navigation_error"] == pytest.approx(2.0)
    assert r["success"] == 1.0
    assert r["oracle_success"] == 1.0
    # TL < d_start: SPL = 10 / max(10, 8) = 1.
    assert r["spl"] == pytest.approx(1.0)
    expected_ndtw = math.exp(-dtw(path, gt) / (3 * 3.0))
    assert r["ndtw"] == pytest.approx(expected_ndtw)
    assert r["sdtw"] == pytest.approx(expected_ndtw)
    assert 0.0 < r["ndtw"] < 1.0


def test_spl_with_path_longer_than_d_start():
    """SPL = d_start / TL when the path is longer than d_start."""
    # Start (0,0,0), goal (4,0,0): d_start = 4. Detour (0,0,0) -> (0,0,3)
    # -> (4,0,3) -> (4,0,1): legs 3 + 4 + 2, so TL = 9; NE = 1 (success).
    # SPL = 1 * 4 / max(4, 9) = 4/9.
    path = np.array([[0, 0, 0], [0, 0, 3], [4, 0, 3], [4, 0, 1]], dtype=float)
    r = run_episode(path, [4, 0, 0], called_stop=True)
    assert r["trajectory_length"] == pytest.approx(9.0)
    assert r["navigation_error"] == pytest.approx(1.0)
    assert r["success"] == 1.0
    assert r["spl"] == pytest.approx(4.0 / 9.0)


def test_success_needs_stop():
    """Ending on the goal without STOP is not a success."""
    path = xs(0, 4, 8, 10)
    gt = xs(0, 10)
    r = run_episode(path, [10, 0, 0], called_stop=False, gt=gt)
    assert r["navigation_error"] == pytest.approx(0.0)
    assert r["success"] == 0.0
    assert r["spl"] == 0.0
    assert r["sdtw"] == 0.0
    # Oracle success and nDTW don't depend on STOP.
    assert r["oracle_success"] == 1.0
    assert r["ndtw"] > 0.0
    r_stop = run_episode(path, [10, 0, 0], called_stop=True, gt=gt)
    assert r_stop["success"] == 1.0
    assert r_stop["sdtw"] == pytest.approx(r["ndtw"])


def test_oracle_success_when_passing_near_goal_but_ending_far():
    """OSR counts a pass near the goal even if the agent ends far away."""
    # Goal at 10; the agent passes 9 (1 m away) then walks back to 2.
    path = xs(0, 5, 9, 5, 2)
    r = run_episode(path, [10, 0, 0], called_stop=True)
    assert r["navigation_error"] == pytest.approx(8.0)
    assert r["oracle_success"] == 1.0
    assert r["success"] == 0.0
    assert r["spl"] == 0.0


def test_oracle_success_counts_reset_position():
    """OSR includes the reset position."""
    # Start 1 m from the goal, wander away, end far.
    path = xs(9, 4, 0)
    r = run_episode(path, [10, 0, 0], called_stop=True)
    assert r["oracle_success"] == 1.0
    assert r["success"] == 0.0


def test_oracle_failure_when_never_close():
    """OSR is 0 when the agent is never within the threshold."""
    path = xs(0, 3, 6)
    r = run_episode(path, [10, 0, 0], called_stop=True)
    assert r["oracle_success"] == 0.0


def test_success_is_strict_at_threshold():
    """Exactly 3.0 m from the goal is not a success (strict <)."""
    # End exactly 3.0 m from the goal: not a success (strict <), not oracle.
    path = xs(0, 7)
    r = run_episode(path, [10, 0, 0], called_stop=True)
    assert r["navigation_error"] == 3.0
    assert r["success"] == 0.0
    assert r["oracle_success"] == 0.0
    # Just inside succeeds.
    r2 = run_episode(xs(0, 7.01), [10, 0, 0], called_stop=True)
    assert r2["success"] == 1.0


def test_success_distance_is_configurable():
    """The success threshold is a constructor parameter."""
    path = xs(0, 8)
    r = run_episode(path, [10, 0, 0], called_stop=True, success_distance=1.0)
    assert r["success"] == 0.0
    r = run_episode(path, [10, 0, 0], called_stop=True, success_distance=2.5)
    assert r["success"] == 1.0


def test_distances_are_3d():
    """Goal distances are full 3-D distances."""
    # Goal 3 m above and 4 m across: NE = 5 even though x/z distance is 4.
    r = run_episode(np.array([[0.0, 0.0, 0.0]]), [0, 3, 4], called_stop=True)
    assert r["navigation_error"] == pytest.approx(5.0)
    assert r["success"] == 0.0


def test_gt_none_gives_nan_dtw_metrics():
    """Without reference locations nDTW and SDTW are nan."""
    r = run_episode(xs(0, 9), [10, 0, 0], called_stop=True, gt=None)
    assert math.isnan(r["ndtw"])
    assert math.isnan(r["sdtw"])
    assert r["success"] == 1.0


def test_episode_ndtw_dedups_stalled_steps():
    """Stalled steps inside an episode do not change nDTW or TL."""
    # Bumping into a wall (same position after a step) must not change nDTW,
    # but TL is unaffected either way (zero-length steps).
    gt = xs(0, 2, 4)
    moving = run_episode(xs(0, 1, 2, 3, 4), [4, 0, 0], True, gt=gt)
    stalled = run_episode(xs(0, 1, 1, 1, 2, 3, 3, 4), [4, 0, 0], True, gt=gt)
    assert stalled["ndtw"] == pytest.approx(moving["ndtw"])
    assert stalled["trajectory_length"] == pytest.approx(4.0)


def test_unreachable_goal():
    """An inf geodesic distance gives NE inf and no success."""

    def geodesic(a: np.ndarray, b: np.ndarray) -> float:
        return math.inf

    m = EpisodeMetrics(geodesic)
    m.reset([0, 0, 0], [1, 0, 0], xs(0, 1))
    m.update([0.5, 0, 0])
    r = m.compute(called_stop=True)
    assert r["navigation_error"] == math.inf
    assert r["success"] == 0.0
    assert r["oracle_success"] == 0.0
    assert r["spl"] == 0.0
    assert r["trajectory_length"] == pytest.approx(0.5)


def test_nan_geodesic_treated_as_unreachable():
    """A nan geodesic distance is treated as unreachable (inf)."""
    m = EpisodeMetrics(lambda a, b: math.nan)
    m.reset([0, 0, 0], [1, 0, 0], None)
    r = m.compute(called_stop=True)
    assert r["navigation_error"] == math.inf
    assert r["success"] == 0.0


def test_start_at_goal_without_moving():
    """Starting on the goal and stopping gives SPL 1, not 0/0."""
    # d_start = TL = 0 and STOP: success with SPL 1 (no 0/0).
    r = run_episode(xs(10), [10, 0, 0], called_stop=True, gt=xs(10))
    assert r["success"] == 1.0
    assert r["spl"] == 1.0
    assert r["ndtw"] == pytest.approx(1.0)


def test_reset_clears_previous_episode():
    """reset() discards the previous episode's positions."""
    m = EpisodeMetrics(euclid)
    m.reset([0, 0, 0], [10, 0, 0], None)
    m.update([9, 0, 0])
    m.reset([0, 0, 0], [10, 0, 0], None)
    m.update([2, 0, 0])
    r = m.compute(called_stop=True)
    assert r["trajectory_length"] == pytest.approx(2.0)
    assert r["oracle_success"] == 0.0


def test_update_copies_position():
    """update() copies the position array it is given."""
    m = EpisodeMetrics(euclid)
    m.reset([0, 0, 0], [10, 0, 0], None)
    pos = np.array([1.0, 0.0, 0.0])
    m.update(pos)
    pos[0] = 100.0  # the caller mutating its buffer must not rewrite history
    assert m.compute(called_stop=False)["trajectory_length"] == pytest.approx(1.0)


def test_update_and_compute_before_reset_raise():
    """update() and compute() before reset() raise RuntimeError."""
    m = EpisodeMetrics(euclid)
    with pytest.raises(RuntimeError):
        m.update([0, 0, 0])
    with pytest.raises(RuntimeError):
        m.compute(called_stop=True)


def test_bad_position_shape_raises():
    """A position that is not a 3-vector is rejected."""
    m = EpisodeMetrics(euclid)
    with pytest.raises(ValueError):
        m.reset([0, 0], [1, 0, 0], None)


# --- aggregate ---------------------------------------------------------------


def test_aggregate_ignores_nan():
    """aggregate() averages each key over its non-nan values."""
    rows = [
        dict.fromkeys(METRIC_KEYS, 1.0),
        dict.fromkeys(METRIC_KEYS, 0.0) | {"ndtw": math.nan, "sdtw": math.nan},
        dict.fromkeys(METRIC_KEYS, 0.5),
    ]
    out = aggregate(rows)
    assert out["episodes"] == 3
    assert out["success"] == pytest.approx(0.5)  # (1 + 0 + 0.5) / 3
    assert out["ndtw"] == pytest.approx(0.75)  # (1 + 0.5) / 2, nan skipped
    assert out["sdtw"] == pytest.approx(0.75)
    assert set(out) == set(METRIC_KEYS) | {"episodes"}


def test_aggregate_all_nan_and_empty():
    """All-nan keys and an empty row list aggregate to nan."""
    out = aggregate([dict.fromkeys(METRIC_KEYS, 1.0) | {"ndtw": math.nan}])
    assert math.isnan(out["ndtw"])
    assert out["spl"] == 1.0
    empty = aggregate([])
    assert empty["episodes"] == 0
    assert all(math.isnan(empty[k]) for k in METRIC_KEYS)


def test_aggregate_of_real_episodes():
    """aggregate() over computed episodes gives hand-checked means."""
    a = run_episode(xs(0, 9), [10, 0, 0], called_stop=True)
    b = run_episode(xs(0, 2), [10, 0, 0], called_stop=True)
    out = aggregate([a, b])
    assert out["success"] == pytest.approx(0.5)
    assert out["navigation_error"] == pytest.approx((1.0 + 8.0) / 2)
    assert out["trajectory_length"] == pytest.approx((9.0 + 2.0) / 2)
    assert math.isnan(out["ndtw"])


def test_update_many_equals_one_update_per_step():
    # The waypoint env records a whole move's steps at once, with their distances from one batched query.
    euclid = lambda a, b: float(np.linalg.norm(np.asarray(a) - np.asarray(b)))  # noqa: E731
    steps = np.array([[0.25 * k, 0.0, 0.1 * k * k] for k in range(1, 9)])
    one, many = EpisodeMetrics(euclid), EpisodeMetrics(euclid)
    for m in (one, many):
        m.reset([0, 0, 0], [2.0, 0, 1.0], steps[::2])
    for p in steps:
        one.update(p)
    many.update_many(steps[:3], [euclid(p, [2.0, 0, 1.0]) for p in steps[:3]])
    many.update_many(steps[3:], [euclid(p, [2.0, 0, 1.0]) for p in steps[3:]])
    assert one.compute(True) == many.compute(True)
    np.testing.assert_array_equal(one.positions, many.positions)
    with pytest.raises(ValueError, match="3 positions but 2 distances"):
        many.update_many(steps[:3], [1.0, 2.0])
