"""VLN-CE's low-level CMA policy (Krantz et al. 2020), acting in ``tinav/VLNCE-v0``.

Per step, with ``C`` the BiLSTM features of the instruction, ``R`` and ``D`` the spatial RGB and
depth feature maps of the current view, and ``a_{t-1}`` the previous action:

- ``s_t = GRU_1([mean(R) W_r; mean(D) W_d; a_{t-1} W_action], s_{t-1})``;
- ``Ĉ_t = Attn(s_t, C)``, then ``R̂_t = Attn(Ĉ_t, R)`` and ``D̂_t = Attn(Ĉ_t, D)`` over the
  cells of the feature maps;
- ``h_t = GRU_2([s_t; Ĉ_t; R̂_t W_r'; D̂_t W_d'; a_{t-1} W_action], h_{t-1})``;
- ``p_t = softmax(h_t W_out)`` over STOP, FORWARD, LEFT and RIGHT.

VLN-CE uses an ImageNet ResNet50 for RGB and a DD-PPO ResNet for depth; neither can be had
offline here, so RGB is a small CNN pretrained on simulator labels (``tinav.agent.pretrain_rgb``)
and frozen, as VLN-CE freezes its ResNet (``--finetune-rgb`` trains it with the policy), and depth
is the waypoint predictor's depth CNN (pretrained on tinav's own houses, frozen, like VLN-CE's depth
encoder).

Training (``python -m tinav.train --model cma``) is VLN-CE's imitation learning: the oracle is
the shortest-path follower to the goal, the loss is inflection-weighted cross-entropy
(coefficient 3.2: a step whose oracle action differs from the previous step's weighs 3.2, and so
does the first step of an episode, as in VLN-CE). By default it runs over a feature store
(:class:`tinav.agent.registry.StorePreset`): teacher-forced episodes first, then DAgger
iterations whose episodes the oracle acts in with probability ``β = p^iteration`` (``p = 0.75``
at the ``default`` preset), else the policy. The online loop (``--loop online``) draws
``β = 0.75^epoch`` (:func:`tinav.agent.oracles.dagger_beta`) instead.

LAW (Raychaudhuri et al. 2021) is the same CMA trained with language-aligned supervision: its
oracle follows the next node of the reference path instead of the geodesic to the goal
(``FollowerOracle(along_path=True)``). ``cma+erg`` and ``law+erg`` add the Graph-CMA ERG of the
current view (``object_dim``): ``Ō_t = Attn(s_{t-1}, O)`` joins the first GRU's input and
``Ô_t = Attn(Ĉ_t, O)`` the second's.
"""

from __future__ import annotations

import torch
from torch import nn

from tinav.actions import NUM_ACTIONS
from tinav.agent.policy import Attention, InstructionEncoder


def ablated(policy: nn.Module, text: torch.Tensor, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """``text, rgb, depth`` with the ones that ``policy`` ablates (its ``ablate_*`` flags) zeroed."""
    flags = (policy.ablate_instruction, policy.ablate_rgb, policy.ablate_depth)
    return tuple(torch.zeros_like(x) if off else x for x, off in zip((text, rgb, depth), flags))


def spatial(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``(B, C, h, w)`` feature map of a conv stack → ``(B, h*w, C)`` cells."""
    f = net(x)
    return f.flatten(2).transpose(1, 2)


class CMAPolicy(nn.Module):
    """The low-level CMA over spatial RGB and depth cells.

    Args:
        rgb_dim: channels of an RGB feature-map cell.
        depth_dim: channels of a depth feature-map cell.
        hidden: size of both GRUs (VLN-CE: 512).
        ablate_instruction: zero the instruction features.
        ablate_rgb: zero the RGB features.
        ablate_depth: zero the depth features.
        object_dim: size of an ERG object feature; None: no ERG (plain CMA).
    """

    def __init__(
        self,
        rgb_dim: int = 128,
        depth_dim: int = 128,
        hidden: int = 512,
        ablate_instruction: bool = False,
        ablate_rgb: bool = False,
        ablate_depth: bool = False,
        object_dim: int | None = None,
    ):
        super().__init__()
        self.ablate_instruction, self.ablate_rgb, self.ablate_depth = ablate_instruction, ablate_rgb, ablate_depth
        self.text = InstructionEncoder()
        c_dim = self.text.out_dim
        self.w_r = nn.Linear(rgb_dim, 256)
        self.w_d = nn.Linear(depth_dim, 128)
        self.action = nn.Embedding(NUM_ACTIONS + 1, 32)  # index 0: no previous action
        o = object_dim or 0
        self.gru1 = nn.GRUCell(256 + 128 + 32 + o, hidden)
        self.attn_c = Attention(hidden, c_dim)
        self.attn_r = Attention(c_dim, rgb_dim)
        self.attn_d = Attention(c_dim, depth_dim)
        self.w_r2 = nn.Linear(rgb_dim, 256)
        self.w_d2 = nn.Linear(depth_dim, 128)
        self.gru2 = nn.GRUCell(hidden + c_dim + 256 + 128 + 32 + o, hidden)
        if object_dim:
            self.attn_o_hist = Attention(hidden, object_dim)
            self.attn_o = Attention(c_dim, object_dim)
        self.object_dim = object_dim
        self.out = nn.Linear(hidden, NUM_ACTIONS)
        self.hidden = hidden

    def initial_state(self, n: int) -> torch.Tensor:
        """``(N, 2, hidden)`` zeros: the two GRUs' states."""
        return torch.zeros(n, 2, self.hidden, device=self.out.weight.device)

    def forward(
        self,
        text: torch.Tensor,
        text_mask: torch.Tensor,
        rgb: torch.Tensor,
        depth: torch.Tensor,
        prev_action: torch.Tensor,
        state: torch.Tensor,
        not_done: torch.Tensor,
        objects: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """One step.

        Args:
            text: ``(B, M, 256)`` instruction features ``C`` (from :attr:`text`).
            text_mask: ``(B, M)`` bool.
            rgb: ``(B, P, rgb_dim)`` RGB feature-map cells.
            depth: ``(B, P', depth_dim)`` depth feature-map cells.
            prev_action: ``(B,)`` long, the previous action + 1 (0 at an episode's start).
            state: ``(B, 2, hidden)`` the GRU states.
            not_done: ``(B,)`` float, 0 where an episode starts (resets the state).
            objects: ``(B, U, object_dim)`` the ERG's ``O`` (with ``object_dim``).

        Returns:
            ``(B, 4)`` logits, the new state, and the attention weights ``{"text", "rgb", "depth"}``.
        """
        text, rgb, depth = ablated(self, text, rgb, depth)
        state = state * not_done[:, None, None]
        a = self.action(prev_action)
        first = [torch.relu(self.w_r(rgb.mean(1))), torch.relu(self.w_d(depth.mean(1))), a]
        extra: dict[str, torch.Tensor] = {}
        if self.object_dim:
            o_bar, extra["objects"] = self.attn_o_hist(state[:, 0], objects)
            first.append(o_bar)
        s = self.gru1(torch.cat(first, dim=-1), state[:, 0])
        c_hat, w_text = self.attn_c(s, text, text_mask)
        r_hat, w_rgb = self.attn_r(c_hat, rgb)
        d_hat, w_depth = self.attn_d(c_hat, depth)
        second = [s, c_hat, torch.relu(self.w_r2(r_hat)), torch.relu(self.w_d2(d_hat)), a]
        if self.object_dim:
            o_hat, extra["objects_text"] = self.attn_o(c_hat, objects)
            second.append(o_hat)
        h = self.gru2(torch.cat(second, dim=-1), state[:, 1])
        return self.out(h), torch.stack([s, h], dim=1), {"text": w_text, "rgb": w_rgb, "depth": w_depth, **extra}
