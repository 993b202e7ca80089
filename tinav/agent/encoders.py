"""Visual encoders and BG-CMA's waypoint predictor, in torch.

No pretrained ResNets can be had offline here, so the encoders are small CNNs trained on tinav's
own data (the depth encoder through the waypoint task).
"""

from __future__ import annotations

import torch
from torch import nn

from tinav.agent.waypoints import NUM_ANGLES, NUM_DISTANCES
from tinav.envs.waypoint import NUM_VIEWS

BINS_PER_VIEW = NUM_ANGLES // NUM_VIEWS  # 10 angle bins (30°) per view


def _conv_stack(channels: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for cin, cout in zip(channels[:-1], channels[1:]):
        layers += [nn.Conv2d(cin, cout, 3, stride=2, padding=1), nn.GroupNorm(min(8, cout), cout), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


class DepthEncoder(nn.Module):
    """Small CNN over depth images.

    The last feature map is pooled to a ``grid × grid`` layout and flattened, so that the
    features keep where in the view (left or right, near the floor or not) an obstacle is.

    Args:
        out_dim: feature size (VLN-CE's depth features are 128-d).
        grid: pooled layout (1: global average pooling).
    """

    def __init__(self, out_dim: int = 128, grid: int = 1):
        super().__init__()
        self.net = _conv_stack([1, 16, 32, 64, 64, 128])
        self.pool = nn.AdaptiveAvgPool2d(grid)
        self.proj = nn.Linear(128 * grid * grid, out_dim)
        self.out_dim = out_dim

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        """Encode depth.

        Args:
            depth: ``(B, H, W, 1)`` or ``(B, 1, H, W)`` float in [0, 1].

        Returns:
            ``(B, out_dim)`` features.
        """
        if depth.shape[-1] == 1:
            depth = depth.permute(0, 3, 1, 2)
        return torch.relu(self.proj(self.pool(self.net(depth)).flatten(1)))


class RGBEncoder(nn.Module):
    """Small CNN over RGB images (uint8 in, normalised inside).

    Args:
        out_dim: feature size.
    """

    def __init__(self, out_dim: int = 256):
        super().__init__()
        self.net = _conv_stack([3, 16, 32, 64, 128, 128])
        self.proj = nn.Linear(128, out_dim)
        self.out_dim = out_dim

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        """Encode RGB.

        Args:
            rgb: ``(B, H, W, 3)`` uint8 or float in [0, 255].

        Returns:
            ``(B, out_dim)`` features.
        """
        x = rgb.permute(0, 3, 1, 2).float() / 255.0 - 0.5
        return torch.relu(self.proj(self.net(x).mean(dim=(2, 3))))


def neighbour_mask(views: int = NUM_VIEWS, reach: int = 1) -> torch.Tensor:
    """Attention mask letting each view see itself and its ``reach`` neighbours on each side (circular).

    Returns:
        ``(views, views)`` bool, True where attention is *blocked* (``nn.MultiheadAttention``'s convention).
    """
    i = torch.arange(views)
    d = (i[:, None] - i[None, :]).abs()
    d = torch.minimum(d, views - d)
    return d > reach


class WaypointPredictor(nn.Module):
    """BG-CMA's candidate waypoint predictor over a 12-view depth panorama.

    Each view's depth features (plus a learned view embedding) go through a 2-layer transformer in
    which a view attends to itself and its two neighbours; each view then scores its own 30° wedge
    as 10 angle bins × 12 distances, and the wedges are stitched into the 120 × 12 heatmap (view
    ``k`` is centred on angle bin ``10 k``).

    Args:
        hidden: transformer width.
        heads: attention heads.
    """

    def __init__(self, hidden: int = 128, heads: int = 4, grid: int = 1):
        super().__init__()
        self.depth = DepthEncoder(hidden, grid)
        self.view_embedding = nn.Parameter(torch.zeros(NUM_VIEWS, hidden))
        layer = nn.TransformerEncoderLayer(hidden, heads, dim_feedforward=2 * hidden, dropout=0.0, batch_first=True)
        self.transformer = nn.TransformerEncoder(layer, num_layers=2, enable_nested_tensor=False)
        self.head = nn.Linear(hidden, BINS_PER_VIEW * NUM_DISTANCES)
        self.register_buffer("mask", neighbour_mask(), persistent=False)

    @classmethod
    def from_state(cls, state: dict) -> WaypointPredictor:
        """A predictor shaped for ``state`` (its depth CNN's pooled layout read off the projection), with it loaded."""
        width = state["depth.proj.weight"].shape[1]
        model = cls(grid=max(1, round((width / 128) ** 0.5)))
        model.load_state_dict(state)
        return model

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        """Score every (angle, distance) cell.

        Args:
            depth: ``(B, 12, H, W, 1)`` depth panorama in [0, 1], view ``k`` at relative heading ``k * 30°``.

        Returns:
            ``(B, 120, 12)`` logits (angle bin ``a`` at relative heading ``a * 3°``).
        """
        return self.score(depth)[0]

    def score(self, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`forward`'s logits and each view's depth features ``(B, 12, hidden)``, the policy's depth input.

        The agents reuse the features, so a decision encodes each depth view once.
        """
        b, v = depth.shape[:2]
        views = self.depth(depth.reshape(b * v, *depth.shape[2:])).reshape(b, v, -1)
        x = self.transformer(views + self.view_embedding, mask=self.mask)
        wedges = self.head(x).reshape(b, v * BINS_PER_VIEW, NUM_DISTANCES)
        # A view's 10 bins run from 15° right of its centre to 12° left: roll so bin 10k is its centre.
        return torch.roll(wedges, shifts=-(BINS_PER_VIEW // 2), dims=1), views
