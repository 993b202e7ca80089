"""BG-CMA's cross-modal-attention policy over candidate waypoints (the base of Graph-CMA).

Per decision step, with ``C`` the BiLSTM features of the instruction and ``V_j`` the fused
features of candidate ``j`` (``[V_rgb W_rgb; V_depth W_depth; sin, cos] W_fuse``, from the view
nearest the candidate), as in the Graph-CMA paper's §3.3 without the ERG terms:

- ``V̄_t = Attn(h_{t-1}, V)`` and ``h_t = GRU([V̄_t, a_{t-1} W_action], h_{t-1})``;
- ``Ĉ_t = Attn(h_t, C)`` and ``V̂_t = Attn(Ĉ_t, V)``;
- ``p_{t,j} = softmax_j([h_t, Ĉ_t, V̂_t] W_a (V_j W_v)^T)`` over the candidates plus STOP (a
  learned candidate vector).

``Attn(q, K) = Σ_k softmax_k(q W_q (K_k W_k)^T / √d) K_k``, dot-product attention with learned
projections of size ``d`` (128). The paper writes it without the ``1/√d``; Graph-CMA's object
attentions can take the paper's form (:class:`tinav.agent.erg.ERGDesign`'s ``scale``). The recurrent
state resets through ``(1 - done)`` masks.

A score ``q · (K_k W + b)`` of every key is computed as ``(q W^T) · K_k + q · b``
(:func:`scores_through`): the same sum in another order, without projecting each of the ``K`` keys.
With the ERG's 100 object rows of 384 values that is most of the attention's cost.
"""

from __future__ import annotations

import torch
from torch import nn

from tinav.agent.text import FEATURE_DIM


def scores_through(query: torch.Tensor, linear: nn.Linear, keys: torch.Tensor) -> torch.Tensor:
    """``query · linear(keys[:, k])`` for every key, ``(B, K)``, without projecting the keys.

    Args:
        query: ``(B, out)``, in ``linear``'s output space.
        linear: the keys' projection ``in → out`` (with or without a bias).
        keys: ``(B, K, in)``.

    ``(query W) · key + query · b`` costs ``out · in`` multiply-adds per row instead of
    ``K · out · in``; it equals the projected form up to float rounding.
    """
    scores = torch.einsum("bi,bki->bk", query @ linear.weight, keys)
    return scores if linear.bias is None else scores + (query @ linear.bias)[:, None]


class Attention(nn.Module):
    """Dot-product attention pooling ``Attn(q, K)`` with learned query and key projections.

    Args:
        q_dim: query size.
        k_dim: key (and value) size.
        hidden: projection size.
        scaled: divide the scores by ``√hidden`` (False: the paper's unscaled dot product).
    """

    def __init__(self, q_dim: int, k_dim: int, hidden: int = 128, scaled: bool = True):
        super().__init__()
        self.q = nn.Linear(q_dim, hidden, bias=False)
        self.k = nn.Linear(k_dim, hidden, bias=False)
        self.scale = hidden**-0.5 if scaled else 1.0

    def forward(self, query: torch.Tensor, keys: torch.Tensor, mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Pool ``keys`` by their match with ``query``.

        Args:
            query: ``(B, q_dim)``.
            keys: ``(B, K, k_dim)``.
            mask: ``(B, K)`` bool, True for valid keys. A row with no valid key pools to 0 with weights 0.

        Returns:
            ``(B, k_dim)`` pooled keys and ``(B, K)`` attention weights.
        """
        scores = scores_through(self.q(query), self.k, keys) * self.scale
        if mask is None:
            w = torch.softmax(scores, dim=-1)
        else:
            # A row with no valid key is softmaxed whole and then zeroed: masking all of it would give NaN
            # weights, and NaN gradients even where the row is multiplied by 0.
            some = mask.any(dim=-1, keepdim=True)
            w = torch.softmax(scores.masked_fill(~mask & some, float("-inf")), dim=-1) * some
        return torch.einsum("bk,bkd->bd", w, keys), w


class InstructionEncoder(nn.Module):
    """BiLSTM over frozen MiniLM token features (the paper's TinyBERT + Bi-LSTM).

    Args:
        in_dim: token feature size (384 for MiniLM-L6).
        hidden: LSTM hidden size per direction.
    """

    def __init__(self, in_dim: int = FEATURE_DIM, hidden: int = 128):
        super().__init__()
        self.lstm = nn.LSTM(in_dim, hidden, batch_first=True, bidirectional=True)
        self.out_dim = 2 * hidden

    def _direction(self, x: torch.Tensor, suffix: str) -> torch.Tensor:
        """One direction of :attr:`lstm` (``suffix`` ``""`` or ``"_reverse"``) run left to right over ``x``."""
        lstm = self.lstm
        weights = [getattr(lstm, f"{name}_l0{suffix}") for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")]
        h0 = x.new_zeros(1, x.shape[0], lstm.hidden_size)
        out, _, _ = torch.lstm(x, (h0, h0), weights, True, 1, 0.0, self.training, False, True)
        return out

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Encode instructions.

        Args:
            tokens: ``(B, M, in_dim)`` token features, 0-padded.
            mask: ``(B, M)`` bool, True for real tokens.

        Returns:
            ``(B, M, 2 * hidden)`` features ``C``; padded positions are zero.
        """
        # Two one-direction passes over the padded batch, the second over each sequence reversed
        # within its length: the packed bidirectional LSTM's outputs, with a backward pass several
        # times cheaper on the CPU than through packed sequences.
        m = tokens.shape[1]
        lengths = mask.sum(1).clamp(min=1)
        t = torch.arange(m, device=tokens.device)[None, :]
        rev = torch.where(t < lengths[:, None], lengths[:, None] - 1 - t, t)[..., None]
        forward = self._direction(tokens, "")
        backward = self._direction(tokens.gather(1, rev.expand(-1, -1, tokens.shape[2])), "_reverse")
        out = torch.cat([forward, backward.gather(1, rev.expand(-1, -1, backward.shape[2]))], dim=-1)
        return out * mask[..., None]


class WaypointCMA(nn.Module):
    """The BG-CMA policy: scores candidate waypoints and STOP.

    Args:
        rgb_dim: RGB feature size of a candidate view.
        depth_dim: depth feature size of a candidate view.
        hidden: GRU and fused feature size.
        ablate_instruction: zero the instruction features.
        ablate_rgb: zero the RGB features.
        ablate_depth: zero the depth features.
    """

    def __init__(
        self,
        rgb_dim: int = 256,
        depth_dim: int = 128,
        hidden: int = 256,
        ablate_instruction: bool = False,
        ablate_rgb: bool = False,
        ablate_depth: bool = False,
    ):
        super().__init__()
        self.ablate_instruction, self.ablate_rgb, self.ablate_depth = ablate_instruction, ablate_rgb, ablate_depth
        self.text = InstructionEncoder()
        c_dim = self.text.out_dim
        self.w_rgb = nn.Linear(rgb_dim, 128)
        self.w_depth = nn.Linear(depth_dim, 64)
        self.w_fuse = nn.Linear(128 + 64 + 2, hidden)
        self.w_action = nn.Linear(2, 32)
        self.stop = nn.Parameter(torch.randn(hidden) * 0.02)
        self.gru = nn.GRUCell(hidden + 32, hidden)
        self.attn_v_hist = Attention(hidden, hidden)
        self.attn_c = Attention(hidden, c_dim)
        self.attn_v = Attention(c_dim, hidden)
        self.w_a = nn.Linear(hidden + c_dim + hidden, hidden)
        self.w_v = nn.Linear(hidden, hidden)
        self.hidden = hidden

    def candidates(self, rgb: torch.Tensor, depth: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
        """Fuse candidate features ``V_j = [V_rgb W_rgb; V_depth W_depth; sin, cos] W_fuse``.

        Args:
            rgb: ``(B, K, rgb_dim)`` features of each candidate's nearest view.
            depth: ``(B, K, depth_dim)``.
            heading: ``(B, K)`` candidate heading offsets in radians.

        Returns:
            ``(B, K, hidden)``.
        """
        if self.ablate_rgb:
            rgb = torch.zeros_like(rgb)
        if self.ablate_depth:
            depth = torch.zeros_like(depth)
        d = torch.stack([heading.sin(), heading.cos()], dim=-1)
        return torch.relu(self.w_fuse(torch.cat([torch.relu(self.w_rgb(rgb)), torch.relu(self.w_depth(depth)), d], dim=-1)))

    def forward(
        self,
        text: torch.Tensor,
        text_mask: torch.Tensor,
        cand: torch.Tensor,
        cand_mask: torch.Tensor,
        prev_heading: torch.Tensor,
        h: torch.Tensor,
        not_done: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """One decision step.

        Args:
            text: ``(B, M, 2 * 128)`` instruction features ``C`` (from :attr:`text`).
            text_mask: ``(B, M)`` bool.
            cand: ``(B, K, hidden)`` fused candidates ``V`` (from :meth:`candidates`).
            cand_mask: ``(B, K)`` bool, True for real candidates.
            prev_heading: ``(B,)`` heading offset of the previous action (0 at the start).
            h: ``(B, hidden)`` recurrent state.
            not_done: ``(B,)`` float, 0 where an episode starts (resets ``h``).

        Returns:
            ``(B, K + 1)`` logits (the last is STOP), the new state ``(B, hidden)``, and the
            attention weights ``{"text": (B, M), "vision": (B, K)}``.
        """
        if self.ablate_instruction:
            text = torch.zeros_like(text)
        h = h * not_done[:, None]
        b = cand.shape[0]
        stop = self.stop.expand(b, 1, -1)
        cands = torch.cat([cand, stop], dim=1)
        mask = torch.cat([cand_mask, torch.ones(b, 1, dtype=torch.bool, device=cand.device)], dim=1)
        v_bar, _ = self.attn_v_hist(h, cands, mask)
        a = torch.relu(self.w_action(torch.stack([prev_heading.sin(), prev_heading.cos()], dim=-1)))
        h = self.gru(torch.cat([v_bar, a], dim=-1), h)
        c_hat, w_text = self.attn_c(h, text, text_mask)
        v_hat, w_vis = self.attn_v(c_hat, cands, mask)
        q = self.w_a(torch.cat([h, c_hat, v_hat], dim=-1))
        logits = scores_through(q, self.w_v, cands)
        return logits.masked_fill(~mask, float("-inf")), h, {"text": w_text, "vision": w_vis}


class GraphCMA(WaypointCMA):
    """Graph-CMA's policy (§3.3): BG-CMA's with the ERG's object features ``O`` (``(B, U, m)``).

    - ``Ō_t = Attn(h_{t-1}, O)`` (weights ``β``) and ``V̄_t = Attn(h_{t-1}, V)``;
    - ``h_t = GRU([Ō_t, V̄_t, a_{t-1} W_action], h_{t-1})``;
    - ``Ĉ_t = Attn(h_t, C)``, ``V̂_t = Attn(Ĉ_t, V)`` and ``Ô_t = Attn(Ĉ_t, O)``;
    - ``p_{t,j} = softmax_j([h_t, Ĉ_t, V̂_t, Ô_t] W_a (V_j W_v)^T)`` over the candidates and STOP.

    Args:
        object_dim: ``m``, the size of an ERG object feature (384 with label embeddings, U one-hot).
        object_mask: ``Ō`` and ``Ô`` attend only over the detected categories (0 where none is).
        object_scaled: the object attentions' scores divided by ``√d`` (False: the paper's unscaled form).
        **kwargs: :class:`WaypointCMA`'s.
    """

    def __init__(self, object_dim: int = FEATURE_DIM, object_mask: bool = False, object_scaled: bool = True, **kwargs):
        super().__init__(**kwargs)
        hidden, c_dim = self.hidden, self.text.out_dim
        self.attn_o_hist = Attention(hidden, object_dim, scaled=object_scaled)
        self.attn_o = Attention(c_dim, object_dim, scaled=object_scaled)
        self.object_mask = object_mask
        self.gru = nn.GRUCell(object_dim + hidden + 32, hidden)
        self.w_a = nn.Linear(hidden + c_dim + hidden + object_dim, hidden)

    def forward(
        self,
        text: torch.Tensor,
        text_mask: torch.Tensor,
        cand: torch.Tensor,
        cand_mask: torch.Tensor,
        prev_heading: torch.Tensor,
        h: torch.Tensor,
        not_done: torch.Tensor,
        objects: torch.Tensor | None = None,
        detected: torch.Tensor | None = None,
        candidate_objects: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """One decision step; as :meth:`WaypointCMA.forward`, with ``objects`` ``(B, U, m)`` the ERG's ``O``.

        ``detected`` ``(B, U)`` bool marks the detected categories (the mask, with ``object_mask``);
        ``candidate_objects`` is :class:`GraphCMAPlus`'s. The attention weights add ``"objects"`` (``β`` of
        ``Ō``, ``(B, U)``) and ``"objects_text"`` (of ``Ô``).
        """
        if self.ablate_instruction:
            text = torch.zeros_like(text)
        h = h * not_done[:, None]
        b = cand.shape[0]
        cands = torch.cat([cand, self.stop.expand(b, 1, -1)], dim=1)
        mask = torch.cat([cand_mask, torch.ones(b, 1, dtype=torch.bool, device=cand.device)], dim=1)
        object_mask = detected if self.object_mask else None
        v_bar, _ = self.attn_v_hist(h, cands, mask)
        o_bar, beta = self.attn_o_hist(h, objects, object_mask)
        a = torch.relu(self.w_action(torch.stack([prev_heading.sin(), prev_heading.cos()], dim=-1)))
        h = self.gru(torch.cat([o_bar, v_bar, a], dim=-1), h)
        c_hat, w_text = self.attn_c(h, text, text_mask)
        v_hat, w_vis = self.attn_v(c_hat, cands, mask)
        o_hat, w_obj = self.attn_o(c_hat, objects, object_mask)
        q = self.w_a(torch.cat([h, c_hat, v_hat, o_hat], dim=-1))
        logits = scores_through(q, self.w_v, cands) + self.object_evidence(w_obj, candidate_objects, cands.shape[1])
        attn = {"text": w_text, "vision": w_vis, "objects": beta, "objects_text": w_obj}
        return logits.masked_fill(~mask, float("-inf")), h, attn

    def object_evidence(self, w_obj: torch.Tensor, candidate_objects: torch.Tensor | None, k: int) -> torch.Tensor | float:
        """What the objects add to each candidate's logit: nothing in the paper's Graph-CMA."""
        return 0.0


class GraphCMAPlus(GraphCMA):
    """Graph-CMA with object evidence per candidate (beyond the paper; the ``graph-cma+`` model).

    The paper's ``Ô`` is one vector for the whole panorama, so it can favour a candidate only through
    the heading features its objects carry. Here the categories detected in candidate ``j``'s own view,
    weighted by the text-keyed object attention ``w`` of ``Ô``, add to that candidate's logit:
    ``p_{t,j} ∝ exp(s_j + g · Σ_u w_u q_{j,u})`` with ``q_{j,u}`` the confidence of category ``u`` in
    view ``j`` (0 if not detected there), ``s_j`` Graph-CMA's score and ``g`` a learned gain. STOP gets
    no evidence.
    """

    def __init__(self, evidence_gain: float = 1.0, **kwargs):
        super().__init__(**kwargs)
        self.evidence_gain = nn.Parameter(torch.tensor(float(evidence_gain)))

    def object_evidence(self, w_obj: torch.Tensor, candidate_objects: torch.Tensor | None, k: int) -> torch.Tensor:
        """``g · Σ_u w_u q_{j,u}`` for each candidate ``j`` (``candidate_objects`` ``(B, K - 1, U)``), 0 for STOP."""
        if candidate_objects is None:
            raise ValueError("graph-cma+ needs each candidate's detections (candidate_objects)")
        ev = torch.einsum("bu,bju->bj", w_obj, candidate_objects) * self.evidence_gain
        return torch.cat([ev, ev.new_zeros(ev.shape[0], k - ev.shape[1])], dim=1)
