"""BG-CMA's agent loop: candidates from the waypoint predictor, the oracle, and acting in the env.

One decision for N agents of ``tinav/VLNCE-Waypoint-v0`` at a time:

1. the waypoint predictor scores the 12-view depth panorama; NMS keeps at most ``K`` candidates;
2. each candidate takes the RGB and depth features of the view nearest its heading;
3. the policy scores the candidates and STOP;
4. the oracle (BG-CMA): STOP within 1.5 m of the goal (geodesic), else the candidate whose end
   point is geodesically closest to the goal; the end point is the straight move cut at its
   first contact by the collision kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from tinav.agent.waypoints import nms

NUM_VIEWS = 12
ORACLE_STOP_DISTANCE = 1.5


@dataclass
class Candidates:
    """Candidate waypoints of a batch, padded to ``K``.

    Attributes:
        heading: ``(N, K)`` heading offsets (radians, positive left).
        distance: ``(N, K)`` metres.
        view: ``(N, K)`` index of the nearest panorama view.
        mask: ``(N, K)`` bool, True for real candidates.
    """

    heading: np.ndarray
    distance: np.ndarray
    view: np.ndarray
    mask: np.ndarray


def propose(predictor: torch.nn.Module, depth: np.ndarray, k: int) -> Candidates:
    """Run the predictor on ``(N, 12, H, W, 1)`` depth panoramas and keep ``k`` candidates each.

    The predictor runs on the whole batch; batched CPU convolutions may differ from one-row ones
    in the last bits, so a row's candidates are not guaranteed bit-identical across batch sizes.
    """
    device = next(predictor.parameters()).device
    with torch.no_grad():
        probs = torch.sigmoid(predictor(torch.as_tensor(depth, dtype=torch.float32, device=device))).cpu().numpy()
    n = len(depth)
    heading, distance = np.zeros((n, k)), np.zeros((n, k))
    mask = np.zeros((n, k), dtype=bool)
    for i, p in enumerate(probs):
        c = nms(p, k)
        heading[i, : len(c)], distance[i, : len(c)], mask[i, : len(c)] = c[:, 0], c[:, 1], True
    view = np.rint(heading / (2 * math.pi / NUM_VIEWS)).astype(np.int64) % NUM_VIEWS
    return Candidates(heading, distance, view, mask)


def propose_ground_truth(core, rows: np.ndarray, k: int) -> Candidates:
    """Candidates from the ground-truth waypoints (for checks of the oracle and the env)."""
    from tinav.agent.waypoints import ground_truth_waypoints, target_heatmap

    n = len(rows)
    heading, distance = np.zeros((n, k)), np.zeros((n, k))
    mask = np.zeros((n, k), dtype=bool)
    for i, r in enumerate(rows):
        c = nms(target_heatmap(ground_truth_waypoints(core.scene[r], core.position[r], float(core.heading[r]))), k)
        heading[i, : len(c)], distance[i, : len(c)], mask[i, : len(c)] = c[:, 0], c[:, 1], True
    view = np.rint(heading / (2 * math.pi / NUM_VIEWS)).astype(np.int64) % NUM_VIEWS
    return Candidates(heading, distance, view, mask)


def oracle(core, rows: np.ndarray, cands: Candidates) -> np.ndarray:
    """BG-CMA's oracle action per row: a candidate index, or ``K`` for STOP."""
    k = cands.mask.shape[1]
    out = np.full(len(rows), k, dtype=np.int64)
    collider = core.mover.collider
    for i, r in enumerate(rows):
        field = core.fields[r]
        if field is None or core.distance[r] < ORACLE_STOP_DISTANCE:
            continue
        valid = np.flatnonzero(cands.mask[i])
        if len(valid) == 0:
            continue
        h = core.heading[r] + cands.heading[i, valid]
        move = np.stack([-np.sin(h) * cands.distance[i, valid], -np.cos(h) * cands.distance[i, valid]], axis=1)
        start = np.repeat(core.position[r][None, [0, 2]], len(valid), axis=0)
        slot = np.full(len(valid), collider.slot(core.scene[r]), dtype=np.int32)
        _, toi = collider.query(slot, start, move)
        ends = start + toi[:, None] * move
        d = field.distance(np.stack([ends[:, 0], np.zeros(len(valid)), ends[:, 1]], axis=1))
        out[i] = int(valid[int(np.argmin(d))])
    return out


def to_env_actions(cands: Candidates, choice: np.ndarray) -> dict[str, np.ndarray]:
    """Waypoint-env actions for the chosen indices (``K`` = STOP)."""
    k = cands.mask.shape[1]
    n = len(choice)
    stop = choice >= k
    idx = np.minimum(choice, k - 1)
    heading = np.where(stop, 0.0, cands.heading[np.arange(n), idx])
    heading = (heading + math.pi) % (2 * math.pi) - math.pi
    distance = np.where(stop, 0.0, cands.distance[np.arange(n), idx])
    return {"stop": stop.astype(np.int64), "heading": heading.astype(np.float32), "distance": distance.astype(np.float32)}


def schedule_beta(epoch: int) -> float:
    """BG-CMA's schedule sampling: the oracle acts with probability ``0.75 ** (epoch // 5 + 1)``."""
    return 0.75 ** (epoch // 5 + 1)
