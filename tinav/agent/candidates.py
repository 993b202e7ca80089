"""BG-CMA's candidate waypoints of one decision, for N agents of ``tinav/VLNCE-Waypoint-v0`` at a time.

1. the waypoint predictor scores the 12-view depth panorama; NMS keeps at most ``K`` candidates
   (:func:`propose`);
2. each candidate takes the RGB and depth features of the view nearest its heading
   (``Candidates.view``);
3. each candidate's distance is cut to the free space the agent's own depth panorama shows along
   its heading (:func:`observed_reach`, given the camera): a candidate never asks to walk
   through a wall the agent sees;
4. the policy scores the candidates and STOP; :func:`to_env_actions` turns the choice into the
   env's action. The oracle that teaches the choice is :func:`tinav.agent.oracles.waypoint_oracle`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from tinav.actions import wrap_angles
from tinav.agent.waypoints import DISTANCE_STEP, nms_batch
from tinav.envs.waypoint import NUM_VIEWS


@dataclass(frozen=True)
class Camera:
    """What turns a depth panorama into free space: the env's camera and the agent's footprint."""

    hfov: float = 90.0
    sensor_height: float = 1.25
    max_depth: float = 10.0
    normalized: bool = True
    radius: float = 0.1

    @classmethod
    def of(cls, cfg) -> Camera:
        """The camera of an env config (``VLNCEConfig``)."""
        return cls(cfg.hfov, cfg.sensor_height, cfg.max_depth, cfg.normalize_depth, cfg.agent_radius)


# Depth pixels this high above the floor (m) are obstacles; lower ones are the floor, higher the ceiling.
OBSTACLE_BAND = (0.1, 1.75)
CLEARANCE = 0.05  # metres kept between the agent's disc and what it sees


def observed_reach(depth: np.ndarray, view: np.ndarray, heading: np.ndarray, camera: Camera) -> np.ndarray:
    """How far (m) the agent's disc can go along each candidate heading before touching what its depth view shows.

    Every pixel of the candidate's view is lifted to a point (z-depth along the optical axis; pixel
    ``(i, j)`` sees along ``right x_c + up y_c + forward``, as the renderer). Points between
    :data:`OBSTACLE_BAND`'s heights are obstacles; the reach is the distance along the heading to the
    first obstacle within ``radius`` of the line, less the radius and :data:`CLEARANCE`.

    Args:
        depth: ``(N, 12, H, W, 1)`` depth panoramas (normalised to [0, 1] if ``camera.normalized``).
        view: ``(N, K)`` the candidates' views.
        heading: ``(N, K)`` their headings (radians, positive left).
        camera: the env's camera and the agent's radius.

    Returns:
        ``(N, K)`` metres (inf where nothing in view blocks the heading).
    """
    n, k = view.shape
    d = np.asarray(depth, dtype=np.float32)[np.arange(n)[:, None], view][..., 0]  # (N, K, H, W)
    if camera.normalized:
        d = d * camera.max_depth
    h, w = d.shape[2:]
    tan_h = math.tan(math.radians(camera.hfov) / 2)
    xc = (((np.arange(w) + 0.5) / w * 2 - 1) * tan_h).astype(np.float32)
    yc = ((1 - (2 * np.arange(h) + 1) / h) * tan_h * h / w).astype(np.float32)
    phi = wrap_angles(heading - view * (2 * math.pi / NUM_VIEWS)).astype(np.float32)[..., None, None]
    right = d * xc
    height = camera.sensor_height + d * yc[:, None]
    along = -right * np.sin(phi) + d * np.cos(phi)
    across = np.abs(right * np.cos(phi) + d * np.sin(phi))
    low, high = OBSTACLE_BAND
    blocking = (height > low) & (height < high) & (d < camera.max_depth * 0.999) & (across < camera.radius) & (along > 0)
    reach = np.where(blocking, along, np.inf).reshape(n, k, -1).min(axis=2)
    return reach - camera.radius - CLEARANCE


@dataclass
class Candidates:
    """Candidate waypoints of a batch, padded to ``K``.

    Attributes:
        heading: ``(N, K)`` heading offsets (radians, positive left).
        distance: ``(N, K)`` metres.
        view: ``(N, K)`` index of the nearest panorama view.
        mask: ``(N, K)`` bool, True for real candidates.
        depth_features: ``(N, 12, D)`` the predictor's depth features of every view (the policy's depth
            input), or None where the candidates did not come from the predictor.
    """

    heading: np.ndarray
    distance: np.ndarray
    view: np.ndarray
    mask: np.ndarray
    depth_features: torch.Tensor | None = None


def propose(predictor: torch.nn.Module, depth: np.ndarray, k: int, camera: Camera | None = None) -> Candidates:
    """Run the predictor on ``(N, 12, H, W, 1)`` depth panoramas and keep ``k`` candidates each.

    With ``camera``, each candidate's distance is cut to :func:`observed_reach` (at least the first
    distance bin, 0.25 m).

    The predictor runs on the whole batch, under ``torch.inference_mode`` (it is frozen); batched
    CPU convolutions may differ from one-row ones in the last bits, so a row's candidates are not
    guaranteed bit-identical across batch sizes.
    """
    device = next(predictor.parameters()).device
    with torch.inference_mode():
        logits, feats = predictor.score(torch.as_tensor(depth, dtype=torch.float32, device=device))
        probs = torch.sigmoid(logits).cpu().numpy()
    heading, distance, _, mask = nms_batch(probs, k)
    view = np.rint(heading / (2 * math.pi / NUM_VIEWS)).astype(np.int64) % NUM_VIEWS
    if camera is not None:
        distance = np.where(mask, np.clip(np.minimum(distance, observed_reach(depth, view, heading, camera)), DISTANCE_STEP, None), 0.0)
    return Candidates(heading, distance, view, mask, feats)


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
