"""The Environment Representation Graph (Graph-CMA §3.2, Algorithm 1), its GCN and the loss L_G (§3.4).

**Nodes** (Algorithm 1, lines 3–11): one node per category, ``U = 100``. Over the ``k`` candidate views
of a step, a category keeps its highest-confidence detection (a strictly higher ``q`` replaces the
kept one, so of equal confidences the first view wins); its node is ``X_u = [sin φ, cos φ, q,
one-hot(u)]`` with ``φ`` the heading of the view it was seen in. Categories never detected are zero
rows. ``D = 3 + U``.

**GCN** (line 12, equation 1): ``Z = ReLU(E · X · W_g)`` with a learned adjacency ``E`` (``U × U``)
and node embedding ``W_g``. The paper's GCN has 5 hidden layers; they stack as
``H_0 = X``, ``H_{l+1} = ReLU(E · H_l · W_l)`` for ``l = 0..4`` with ``W_0: D × h``, ``W_1..W_3:
h × h`` and ``W_4: h × U``, so ``Z = H_5`` is ``U × U`` as in the paper. One adjacency ``E`` (the
relations between categories) is shared by the layers; it starts as the identity plus noise.
The weights start with He (Kaiming) initialisation for ReLU: with PyTorch's default ``nn.Linear``
initialisation each of the 5 layers shrank the signal about 2.5×, so ``Z`` and ``O`` started about
50× smaller than the first layer's output. He initialisation fixed that scale, but not the uniform
object attention: a trained Graph-CMA's text-keyed attention stayed uniform over the detected
categories (entropy / log U 0.999–1.000 on three seeds, README "Benchmark v2"), for the reasons
below that :class:`ERGDesign` addresses.

**Label attention** (lines 13–14, equation 2): ``O = ReLU(Z · D_lab)`` with ``D_lab`` (``U × 384``)
the frozen MiniLM embeddings of the category words: no parameters. The ``one-hot O`` ablation
replaces ``D_lab`` by the identity.

**The design's options** (:class:`ERGDesign`; the paper is silent on each, and the first runs used
``ERGDesign.legacy()``, which left the object attention uniform):

- ``anchor``: ``Z ← Z + diag(q)``, a residual around the 5-layer GCN with its last layer started
  ten times smaller, so that at initialisation ``O_u ≈ ReLU(q_u · D_lab[u])``: row ``u`` of ``O`` is
  category ``u``'s own label embedding, as equation 2 reads when ``Z`` is "the attention map" of
  object ``u`` over the labels. Without it, the random last layer mixes the label columns, and a row
  of ``O`` does not know which object it is (its own label ranked 46th of 99 on a trained checkpoint).
- ``labels``: ``sentence`` (the mean-pooled, L2-normalised MiniLM token features of the name) or
  ``centred`` (the same less their mean row, then normalised again). The paper's "same space" is the
  text encoder's: the labels and the instruction are both embedded by TinyBERT, here MiniLM, whose
  token features the instruction's BiLSTM reads; ``sentence`` is that space. The rows of ``D_lab``
  share a mean direction (norm 0.39), which a non-negative ``Z`` adds up into every row of ``O``
  (detected rows' pairwise cosine 0.96); ``centred`` removes it.
- ``mask``: the object attentions ``Ō`` and ``Ô`` see only the detected categories (with none
  detected, both are 0). The paper's ERG has "empty" nodes for the undetected categories; their rows
  of ``O`` are not zero after the GCN, and took 62 % of ``Ô``'s magnitude.
- ``lg_on``: L_G's edge features from ``H_4`` (``hidden``) or from ``O`` (``objects``), what the
  policy reads: on ``H_4`` alone, training could switch ``O`` off (its detected rows fell from 2.25
  to 0.43) without L_G noticing.
- ``scale``: the object attentions' scores as the paper's equations state them, ``q W_q (k W_k)^T``
  (``paper``), or divided by ``√d`` as the other attentions are (``scaled``).

**Edge features and L_G**: the relation of objects ``u`` and ``v`` at a step is
``e_uv = H_4[u] ⊙ H_4[v]``, the element-wise product of their states in the GCN's last hidden layer
(``h``-dimensional; it sees both nodes after four rounds of message passing over ``E``). L_G is an
InfoNCE over the pairs detected at two adjacent steps ``t`` and ``t+1`` of an episode: for each
such pair ``p``, the anchor ``e_p(t)``, the positive ``e_p(t+1)`` and, as negatives, the other
pairs' ``e_p'(t+1)``: ``L_G = mean_p -log softmax_p'(cos(e_p(t), e_p'(t+1)) / τ)[p]``. With
``lg_on = "objects"`` the edge is ``O[u] ⊙ O[v]`` instead.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
import torch
from torch import nn

from tinav.agent.detect import Detection
from tinav.scene.categories import CATEGORY_NAMES, NUM_CATEGORIES

NODE_DIM = 3 + NUM_CATEGORIES
ANCHORED_LAST_LAYER = 0.1
"""With ``anchor``, the GCN's last layer starts this many times its He initialisation (``Z ≈ diag(q)``)."""


@dataclass(frozen=True)
class ERGDesign:
    """How the ERG and Graph-CMA's object attentions are built (see the module docstring, "The design's options").

    The defaults are the fixed design; :meth:`legacy` is the design the runs before it used (a checkpoint
    without these fields loads as that).
    """

    anchor: bool = True
    """``Z ← Z + diag(q)`` with the GCN's last layer started small: ``O_u ≈ ReLU(q_u · D_lab[u])`` at init."""
    labels: Literal["sentence", "centred"] = "centred"
    """``D_lab``: MiniLM's mean-pooled, normalised name embeddings, or the same less their mean row (renormalised)."""
    mask: bool = True
    """The object attentions see only the detected categories (0 where none is)."""
    lg_on: Literal["hidden", "objects"] = "objects"
    """L_G's edge features from the GCN's last hidden layer ``H_4`` or from ``O``."""
    scale: Literal["scaled", "paper"] = "paper"
    """The object attentions' scores unscaled, as the paper writes them, or divided by ``√d``."""

    @classmethod
    def legacy(cls) -> ERGDesign:
        """The design of every run before the ERG issue (the shipped ``graph-cma-r2r`` too)."""
        return cls(anchor=False, labels="sentence", mask=False, lg_on="hidden", scale="scaled")

    def as_dict(self) -> dict:
        return asdict(self)


def centred_labels(labels: np.ndarray) -> np.ndarray:
    """``D_lab`` less its mean row, each row renormalised to unit length."""
    c = labels - labels.mean(axis=0, keepdims=True)
    return (c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-12)).astype(np.float32)


def erg_nodes(detections: list[Detection], num_categories: int = NUM_CATEGORIES) -> np.ndarray:
    """Algorithm 1's node matrix ``X`` ``(U, 3 + U)`` from one step's detections over the candidate views."""
    x = np.zeros((num_categories, 3 + num_categories), np.float32)
    best = np.zeros(num_categories)
    for d in detections:
        if d.confidence > best[d.category]:
            best[d.category] = d.confidence
            x[d.category, :3] = (np.sin(d.heading), np.cos(d.heading), d.confidence)
            x[d.category, 3 + d.category] = 1.0
    return x


def candidate_columns(detections: list[Detection], views: np.ndarray, k: int, num_categories: int = NUM_CATEGORIES) -> np.ndarray:
    """``(U, k)``: each category's highest confidence in each candidate's own view (0: not detected there).

    ``views[i]`` is the candidate whose view is a detection's ``view`` ``i`` (the ``graph-cma+`` columns that
    follow :func:`erg_nodes`' ``D``).
    """
    q = np.zeros((num_categories, k), np.float32)
    for d in detections:
        j = views[d.view]
        q[d.category, j] = max(q[d.category, j], d.confidence)
    return q


class GCN(nn.Module):
    """``Z = ReLU(E · H · W)`` stacked over 5 layers with a shared learned adjacency ``E``.

    Args:
        num_nodes: ``U``.
        in_dim: ``D``.
        hidden: ``h``.
        layers: number of layers (the paper's 5).
        anchor: add ``diag(q)`` (the nodes' confidences) to ``Z``, and start the last layer small.
    """

    def __init__(self, num_nodes: int = NUM_CATEGORIES, in_dim: int = NODE_DIM, hidden: int = 128, layers: int = 5, anchor: bool = False):
        super().__init__()
        self.adjacency = nn.Parameter(torch.eye(num_nodes) + 0.01 * torch.randn(num_nodes, num_nodes))
        dims = [in_dim] + [hidden] * (layers - 1) + [num_nodes]
        self.weights = nn.ModuleList(nn.Linear(a, b, bias=False) for a, b in zip(dims[:-1], dims[1:]))
        for w in self.weights:  # keeps the signal's scale through the ReLU layers (see the module docstring)
            nn.init.kaiming_normal_(w.weight, nonlinearity="relu")
        if anchor:
            with torch.no_grad():
                self.weights[-1].weight.mul_(ANCHORED_LAST_LAYER)
        self.hidden, self.anchor = hidden, anchor

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, U, D)`` nodes → ``Z`` ``(B, U, U)`` and the last hidden layer ``H_4`` ``(B, U, h)``."""
        h = x
        hidden = x
        for k, w in enumerate(self.weights):
            if k == len(self.weights) - 1:
                hidden = h
            h = torch.relu(torch.einsum("uv,bvd->bud", self.adjacency, w(h)))
        if self.anchor:
            h = h + torch.diag_embed(x[..., 2])
        return h, hidden


class ERG(nn.Module):
    """Nodes → ``O = ReLU(Z · D_lab)`` with the GCN's ``Z``.

    Args:
        label_embeddings: ``(U, m)`` frozen category embeddings ``D_lab``; None: the identity (one-hot O).
        hidden: GCN hidden size.
        design: the anchor, the labels' centring and L_G's features (the mask and the scale are the
            policy's); default: :meth:`ERGDesign.legacy`.
    """

    def __init__(self, label_embeddings: np.ndarray | None, hidden: int = 128, design: ERGDesign | None = None):
        super().__init__()
        self.design = design = design or ERGDesign.legacy()
        self.gcn = GCN(hidden=hidden, anchor=design.anchor)
        lab = np.eye(NUM_CATEGORIES, dtype=np.float32) if label_embeddings is None else np.asarray(label_embeddings, np.float32)
        if label_embeddings is not None and design.labels == "centred":
            lab = centred_labels(lab)
        self.register_buffer("labels", torch.from_numpy(lab))
        self.out_dim = lab.shape[1]

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """``(B, U, D)`` nodes → ``{"O": (B, U, m), "Z": (B, U, U), "H": (B, U, h), "G": L_G's states, "detected": (B, U)}``.

        Columns past ``D`` (``graph-cma+``'s per-candidate confidences, :func:`candidate_columns`) are not the GCN's.
        """
        x = x[..., :NODE_DIM]
        z, hidden = self.gcn(x)
        o = torch.relu(z @ self.labels)
        return {"O": o, "Z": z, "H": hidden, "G": o if self.design.lg_on == "objects" else hidden, "detected": x[..., 2] > 0}


# ---------------------------------------------------------------------------------------------
# Grounding: the categories an instruction names, and a loss that puts Ô's weight on them
# ---------------------------------------------------------------------------------------------
_WORD = re.compile(r"[a-z]+")


def mentioned_categories(text: str, names=CATEGORY_NAMES) -> set[int]:
    """Indices of the categories an instruction names, longest name first ("dining table" is not also "table")."""
    words = _WORD.findall(text.lower())
    order = sorted(range(len(names)), key=lambda u: -len(names[u].split()))
    used = np.zeros(len(words), dtype=bool)
    found = set()
    for u in order:
        name = names[u].split()
        n = len(name)
        for i in range(len(words) - n + 1):
            if not used[i : i + n].any() and words[i : i + n] == name:
                used[i : i + n] = True
                found.add(u)
    return found


def grounding_loss(w: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``-log Σ_{u in target} w_u``, averaged over the rows with such a category (0 if none).

    ``w``: ``(B, U)`` attention weights over the categories; ``target``: ``(B, U)`` bool, the named and detected ones.
    """
    has = target.any(1)
    if not has.any():
        return w.sum() * 0.0
    return -torch.log((w * target).sum(1)[has].clamp(min=1e-8)).mean()


class NamedCategories:
    """Which categories each episode's instruction names, as ``(N, U)`` masks, each episode's computed once."""

    def __init__(self, names=CATEGORY_NAMES):
        self.names = names
        self._masks: dict[int, np.ndarray] = {}

    def of(self, episodes) -> np.ndarray:
        """``(len(episodes), U)`` bool: the categories named by each episode's instruction (none for ``None``)."""
        out = np.zeros((len(episodes), len(self.names)), dtype=bool)
        for i, e in enumerate(episodes):
            if e is None:
                continue
            if e.episode_id not in self._masks:
                mask = np.zeros(len(self.names), dtype=bool)
                mask[sorted(mentioned_categories(e.instruction_text, self.names))] = True
                self._masks[e.episode_id] = mask
            out[i] = self._masks[e.episode_id]
        return out


def label_embeddings(minilm) -> np.ndarray:
    """``D_lab`` ``(U, 384)``: the frozen MiniLM sentence embeddings of the category names."""
    return np.stack([minilm.sentence(name) for name in CATEGORY_NAMES]).astype(np.float32)


def detected_pairs(x_now: np.ndarray, x_next: np.ndarray, max_pairs: int = 64, rng: np.random.Generator | None = None) -> np.ndarray:
    """Pairs ``(u, v)``, ``u < v``, of categories detected in both node matrices (at most ``max_pairs``)."""
    both = np.flatnonzero((x_now[:, 2] > 0) & (x_next[:, 2] > 0))
    if len(both) < 2:
        return np.zeros((0, 2), np.int64)
    iu, iv = np.triu_indices(len(both), k=1)
    pairs = np.stack([both[iu], both[iv]], axis=1)
    if len(pairs) > max_pairs:
        rng = rng or np.random.default_rng(0)
        pairs = pairs[np.sort(rng.choice(len(pairs), max_pairs, replace=False))]
    return pairs


def batched_info_nce(hidden_now: torch.Tensor, hidden_next: torch.Tensor, pairs: list[np.ndarray], tau: float) -> torch.Tensor:
    """L_G: the mean over graphs of each graph's InfoNCE over its pairs, in one batched pass.

    A graph's edge feature of pair ``(u, v)`` is ``e_uv = H[u] ⊙ H[v]``; the anchor of pair ``p`` is its edge at
    ``t``, its positive the same pair's edge at ``t+1``, and every other pair of the graph at ``t+1`` a negative.

    Args:
        hidden_now: ``(T, U, h)`` the graphs' hidden states at ``t`` (the anchors' side).
        hidden_next: ``(T, U, h)`` at ``t+1``.
        pairs: ``T`` arrays ``(P_t, 2)``, each with ``P_t >= 2``.
        tau: the temperature.

    The pairs are padded to the longest ``P``; a padded pair is no negative of any anchor (its
    logit is ``-inf``) and no anchor of the loss, so each graph's term is its own InfoNCE, up to float
    rounding.
    """
    t, p_max = len(pairs), max(len(p) for p in pairs)
    idx = np.zeros((t, p_max, 2), np.int64)
    valid = np.zeros((t, p_max), bool)
    for k, p in enumerate(pairs):
        idx[k, : len(p)], valid[k, : len(p)] = p, True
    idx_t, valid_t = torch.from_numpy(idx).to(hidden_now.device), torch.from_numpy(valid).to(hidden_now.device)
    g = torch.arange(t, device=hidden_now.device)[:, None]

    def edges(h: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(h[g, idx_t[..., 0]] * h[g, idx_t[..., 1]], dim=-1, eps=1e-8)

    logits = (edges(hidden_now) @ edges(hidden_next).transpose(1, 2) / tau).masked_fill(~valid_t[:, None, :], float("-inf"))
    target = torch.arange(p_max, device=logits.device).repeat(t)
    ce = nn.functional.cross_entropy(logits.reshape(t * p_max, p_max), target, reduction="none").reshape(t, p_max)
    per_graph = torch.where(valid_t, ce, torch.zeros_like(ce)).sum(1) / valid_t.sum(1)
    return per_graph.mean()


class GraphLoss:
    """λ·L_G of a rollout: between each row's ERG now and at its previous step, over the rows still in the same episode.

    Args:
        lambda_g: the weight λ (0: no L_G).
        tau: the temperature τ.
    """

    def __init__(self, lambda_g: float, tau: float):
        self.lambda_g, self.tau = lambda_g, tau
        self.last_nodes = self.last_hidden = None
        self.values: list[float] = []

    def step(self, nodes: np.ndarray, hidden: torch.Tensor, same_episode: np.ndarray, rng: np.random.Generator):
        """The weighted loss of this step (0.0 without pairs); remembers this step for the next.

        Args:
            nodes: ``(N, U, D)`` ERG nodes of this step.
            hidden: ``(N, U, h)`` the states L_G acts on this step (the ERG's ``"G"``: ``H_4``, or ``O``).
            same_episode: ``(N,)`` rows whose previous step is of the same episode.
            rng: draws the pairs (:func:`detected_pairs`).
        """
        rows, pairs = [], []
        if self.last_nodes is not None and self.lambda_g > 0:
            for i in np.flatnonzero(same_episode):
                p = detected_pairs(self.last_nodes[i], nodes[i], rng=rng)
                if len(p) >= 2:
                    rows.append(i)
                    pairs.append(p)
        last, self.last_nodes, self.last_hidden = self.last_hidden, nodes, hidden
        if not rows:
            return 0.0
        l_g = batched_info_nce(last[rows], hidden[rows], pairs, self.tau)
        self.values.append(float(l_g.item()))
        return self.lambda_g * l_g

    def detach(self) -> None:
        """After an update the graph is freed: keep the previous step's states as constants."""
        if self.last_hidden is not None:
            self.last_hidden = self.last_hidden.detach()

    def mean(self) -> float | None:
        """The mean unweighted L_G of the steps that had pairs (None if none had)."""
        return float(np.mean(self.values)) if self.values else None
