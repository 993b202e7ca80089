"""BG-CMA's candidate waypoints of one decision, for N agents of ``tinav/VLNCE-Waypoint-v0`` at a time.

1. the waypoint predictor scores the 12-view depth panorama; NMS keeps at most ``K`` candidates
   (:func:`propose`);
2. each candidate takes the RGB and depth features of the view nearest its heading
   (``Candidates.view``);
3. the policy scores the candidates and STOP; :func:`to_env_actions` turns the choice into the
   env's action. The oracle that teaches the choice is :func:`tinav.agent.oracles.waypoint_oracle`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from tinav.actions import wrap_angles
from tinav.agent.waypoints import ground_truth_waypoints, nms, target_heatmap
from tinav.envs.waypoint import NUM_VIEWS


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
    n = len(rows)
    heading, distance = np.zeros((n, k)), np.zeros((n, k))
    mask = np.zeros((n, k), dtype=bool)
    for i, r in enumerate(rows):
        c = nms(target_heatmap(ground_truth_waypoints(core.scene[r], core.position[r], float(core.heading[r]))), k)
        heading[i, : len(c)], distance[i, : len(c)], mask[i, : len(c)] = c[:, 0], c[:, 1], True
    view = np.rint(heading / (2 * math.pi / NUM_VIEWS)).astype(np.int64) % NUM_VIEWS
    return Candidates(heading, distance, view, mask)


def to_env_actions(cands: Candidates, choice: np.ndarray) -> dict[str, np.ndarray]:
    """Waypoint-env actions for the chosen indices (``K`` = STOP)."""
    k = cands.mask.shape[1]
    n = len(choice)
    stop = choice >= k
    idx = np.minimum(choice, k - 1)
    heading = np.where(stop, 0.0, cands.heading[np.arange(n), idx])
    heading = wrap_angles(heading)
    distance = np.where(stop, 0.0, cands.distance[np.arange(n), idx])
    return {"stop": stop.astype(np.int64), "heading": heading.astype(np.float32), "distance": distance.astype(np.float32)}
