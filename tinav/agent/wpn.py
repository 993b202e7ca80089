"""Waypoint Models' language-conditioned waypoint prediction network (Krantz et al., ICCV 2021): WPN.

From a 12-view panorama and the instruction, each decision picks a view (or STOP), a distance bin
and a continuous heading offset within the view: a relative waypoint. The released VLN-CE code
(``vlnce_baselines/models/waypoint_predictors.py``, ``WaypointPredictionNet``) is followed layer by
layer, in its best variant with a released checkpoint (``2-wpn-dc.yaml``: discrete distance,
continuous offset; val_unseen SR 0.36):

1. a visual-history GRU over the mean of the views' RGB features, the previous waypoint
   ``(sin, cos of its view's heading, its offset, its distance)`` and the features of the view chosen
   at the previous decision;
2. attention of that state over the instruction's tokens, ``c_t``;
3. per view, attention of ``c_t`` over the view's RGB and depth feature-map cells;
4. attention of ``c_t`` over the 12 views (their RGB, depth and angle features), then a main GRU over
   ``[c_t, the panorama feature, the history state, the previous waypoint]``;
5. heads: view ``i``'s logit ``f_i · W x_t`` with a STOP logit from ``x_t`` (13 choices), and per view
   a distance bin (6 bins, 0.25 to 2.75 m) and an offset mean ``(π/12) tanh(·)`` from ``[f_i, x_t]``.

The discretisation (:func:`to_bins`, :func:`from_bins`): view ``i`` looks at ``i · 30°``
(counter-clockwise, as ``tinav/VLNCE-Waypoint-v0``'s panorama), the offset is the rest within
``±15°``, distance bin ``k`` is ``0.25 + 0.5 k`` metres.

Where tinav differs (the Waypoint Models issue): the frozen small CNNs' 2 x 2 cells instead of a
ResNet-18 and a DD-PPO ResNet-50's 4 x 4; MiniLM and a BiLSTM instead of GloVe; the mask of the
instruction attention masks the padding (the released code multiplies the scores by the mask).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from tinav.actions import wrap_angles
from tinav.agent.cma import ablated
from tinav.agent.policy import InstructionEncoder, scores_through

NUM_PANO = 12
PANO_ANGLE = 2 * math.pi / NUM_PANO
"""Radians between two views of the panorama (30°)."""
DISTANCES = 0.25 + 0.5 * np.arange(6)
"""Metres of the distance bins (VLN-CE's ``discrete_distances: 6``, from 0.25 m in 0.5 m steps)."""
OFFSET_LIMIT = PANO_ANGLE / 2
"""The offset's range, ``±15°`` (``offset_limit = π / num_panos``)."""
STOP = NUM_PANO
"""The choice index of STOP (after the 12 views)."""


def to_bins(heading: np.ndarray, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Relative waypoints → ``(view, distance bin, offset)``.

    Args:
        heading: radians relative to the agent, positive left.
        distance: metres.

    Returns:
        The nearest view ``0..11``, the nearest distance bin ``0..5`` (clipped to the bins' range) and
        the offset from the view's heading, in ``[-15°, 15°]``.
    """
    h = np.asarray(heading, np.float64)
    view = np.rint(h / PANO_ANGLE).astype(np.int64) % NUM_PANO
    offset = wrap_angles(h - view * PANO_ANGLE)
    k = np.clip(np.rint((np.asarray(distance, np.float64) - DISTANCES[0]) / (DISTANCES[1] - DISTANCES[0])), 0, len(DISTANCES) - 1)
    return view, k.astype(np.int64), offset


def from_bins(view: np.ndarray, distance_bin: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(view, distance bin, offset)`` → the relative waypoint's ``(heading in (-π, π], distance in metres)``."""
    heading = wrap_angles(np.asarray(view) * PANO_ANGLE + np.asarray(offset, np.float64))
    return heading, DISTANCES[np.asarray(distance_bin)]


class _Attend(nn.Module):
    """Scaled dot-product attention of a query over keys ``K = keys W_k`` and values (masked keys get no weight).

    The scores are :func:`tinav.agent.policy.scores_through`'s: the keys are never projected one by one.
    """

    def __init__(self, q_dim: int, k_dim: int, hidden: int = 128):
        super().__init__()
        self.q = nn.Linear(q_dim, hidden)
        self.k = nn.Linear(k_dim, hidden)
        self.scale = hidden**-0.5

    def forward(self, q: torch.Tensor, keys: torch.Tensor, values: torch.Tensor, mask: torch.Tensor | None = None):
        """``(B, q_dim)``, ``(B, K, k_dim)``, ``(B, K, v_dim)`` → ``(B, v_dim)`` and ``(B, K)`` weights."""
        scores = scores_through(self.q(q), self.k, keys) * self.scale
        if mask is not None:
            scores = scores.masked_fill(~mask, float("-inf"))
        w = torch.softmax(scores, -1)
        return torch.einsum("bk,bkd->bd", w, values), w


class WaypointPredictionNet(nn.Module):
    """WPN over the panorama's frozen RGB and depth cells.

    Args:
        rgb_dim: channels of an RGB feature-map cell.
        depth_dim: channels of a depth feature-map cell.
        cells: feature-map cells per view.
        hidden: both GRUs' size (VLN-CE: 256).
        ablate_instruction: zero the instruction features.
        ablate_rgb: zero the RGB features.
        ablate_depth: zero the depth features.
    """

    def __init__(
        self,
        rgb_dim: int = 128,
        depth_dim: int = 128,
        cells: int = 4,
        hidden: int = 256,
        ablate_instruction: bool = False,
        ablate_rgb: bool = False,
        ablate_depth: bool = False,
    ):
        super().__init__()
        self.ablate_instruction, self.ablate_rgb, self.ablate_depth = ablate_instruction, ablate_rgb, ablate_depth
        self.text = InstructionEncoder()
        c = self.text.out_dim
        self.hidden = hidden
        angles = torch.arange(NUM_PANO) * PANO_ANGLE
        self.register_buffer(
            "angle", torch.stack([angles.sin(), angles.cos(), torch.zeros(NUM_PANO), torch.ones(NUM_PANO)], 1), persistent=False
        )
        # 1. the visual history
        self.rgb_mean = nn.Linear(rgb_dim, 128)
        self.rgb_hist = nn.Linear(rgb_dim, 128)
        self.depth_hist = nn.Linear(depth_dim * cells, 128)
        self.visual_rnn = nn.GRUCell(128 + 4 + 128 + 128, hidden)
        # 2. the instruction; 3. each view's cells; 4. the views
        self.attn_text = _Attend(hidden, c)
        self.attn_rgb = _Attend(c, rgb_dim)
        self.rgb_v = nn.Linear(rgb_dim, 128)
        self.attn_depth = _Attend(c, depth_dim)
        self.depth_v = nn.Linear(depth_dim, 128)
        view_dim = 128 + 128 + 4
        self.attn_pano = _Attend(c, view_dim)
        self.pano_out = nn.Sequential(nn.Linear(view_dim, view_dim), nn.LayerNorm(view_dim))
        self.main_in = nn.Linear(c + view_dim + hidden + 4, hidden)
        self.main_rnn = nn.GRUCell(hidden, hidden)
        # 5. heads
        self.pano_key = nn.Linear(hidden, view_dim)
        self.stop = nn.Linear(hidden, 1)
        nn.init.zeros_(self.stop.bias)
        self.distance = nn.Linear(view_dim + hidden, len(DISTANCES))
        self.offset = nn.Linear(view_dim + hidden, 1)

    def initial_state(self, n: int) -> torch.Tensor:
        """``(N, 2, hidden)`` zeros: the history and main GRUs' states."""
        return torch.zeros(n, 2, self.hidden, device=self.stop.weight.device)

    def forward(
        self,
        text: torch.Tensor,
        text_mask: torch.Tensor,
        rgb: torch.Tensor,
        depth: torch.Tensor,
        prev_waypoint: torch.Tensor,
        prev_view: torch.Tensor,
        state: torch.Tensor,
        not_done: torch.Tensor,
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, dict[str, torch.Tensor]]:
        """One decision.

        Args:
            text: ``(B, M, 256)`` instruction features ``C`` (from :attr:`text`).
            text_mask: ``(B, M)`` bool.
            rgb: ``(B, 12, P, rgb_dim)`` the panorama's RGB feature-map cells.
            depth: ``(B, 12, P, depth_dim)`` its depth cells.
            prev_waypoint: ``(B, 4)`` ``(sin, cos of the previous view's heading, offset, distance)``,
                zeros at an episode's start.
            prev_view: ``(B,)`` long, the view chosen at the previous decision (its features are the
                history's), ``-1`` at an episode's start.
            state: ``(B, 2, hidden)`` the GRU states.
            not_done: ``(B,)`` float, 0 where an episode starts (resets the state).

        Returns:
            ``{"choice": (B, 13) logits (12 views, then STOP), "distance": (B, 12, 6) logits,
            "offset": (B, 12) radians}``, the new state, and the attention weights ``{"text": (B, M),
            "pano": (B, 12)}``.
        """
        text, rgb, depth = ablated(self, text, rgb, depth)
        b = rgb.shape[0]
        state = state * not_done[:, None, None]
        first = (prev_view < 0) | (not_done == 0)
        prev_wp = prev_waypoint * (~first)[:, None]
        pick = prev_view.clamp(min=0)
        hist_rgb = torch.relu(self.rgb_hist(rgb[torch.arange(b), pick].mean(1))) * (~first)[:, None]
        hist_depth = torch.relu(self.depth_hist(depth[torch.arange(b), pick].flatten(1))) * (~first)[:, None]
        mean_rgb = torch.relu(self.rgb_mean(rgb.mean(2))).mean(1)
        h_vis = self.visual_rnn(torch.cat([mean_rgb, prev_wp, hist_rgb, hist_depth], -1), state[:, 0])
        c_t, w_text = self.attn_text(h_vis, text, text, text_mask)
        # each view's cells, attended by c_t (views folded into the batch)
        n, p = NUM_PANO, rgb.shape[2]
        cq = c_t[:, None].expand(b, n, c_t.shape[-1]).reshape(b * n, -1)
        r, _ = self.attn_rgb(cq, rgb.reshape(b * n, p, -1), self.rgb_v(rgb.reshape(b * n, p, -1)))
        d, _ = self.attn_depth(cq, depth.reshape(b * n, p, -1), self.depth_v(depth.reshape(b * n, p, -1)))
        views = torch.cat([r.view(b, n, -1), d.view(b, n, -1), self.angle[None].expand(b, n, 4)], -1)  # (B, 12, 260)
        pano, w_pano = self.attn_pano(c_t, views, views)
        pano = self.pano_out(pano)
        x = self.main_rnn(torch.relu(self.main_in(torch.cat([c_t, pano, h_vis, prev_wp], -1))), state[:, 1])
        choice = torch.cat([torch.einsum("bvd,bd->bv", views, self.pano_key(x)), self.stop(x)], -1)
        per_view = torch.cat([views, x[:, None].expand(b, n, x.shape[-1])], -1)
        out = {
            "choice": choice,
            "distance": self.distance(per_view),
            "offset": OFFSET_LIMIT * torch.tanh(self.offset(per_view)[..., 0]),
        }
        return out, torch.stack([h_vis, x], 1), {"text": w_text, "pano": w_pano}
