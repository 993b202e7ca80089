"""The agents: encoders, predictor, policy and ERG put together, and their decision step.

Two families, by action level (which model is which is :mod:`tinav.agent.registry`'s to say):

- :class:`WaypointAgent` (BG-CMA) and :class:`GraphAgent` (Graph-CMA: BG-CMA with the detector
  and the ERG) choose among the waypoint predictor's candidates, or STOP, in
  ``tinav/VLNCE-Waypoint-v0``;
- ``tinav.agent.lowlevel.LowLevelAgent`` (CMA and LAW, each with or without the ERG, and SASRA) chooses
  one of VLN-CE's four actions in ``tinav/VLNCE-v0``; ``tinav.agent.wpn_agent.WPNAgent`` (Waypoint
  Models) predicts its own waypoint. Both build on the shared pieces here (:class:`CellEncoders`,
  :class:`ERGPart`, :class:`InstructionCache`).

In every agent the waypoint predictor and its depth CNN are frozen, and so is the RGB CNN, as
BG-CMA freezes its ResNets: no ImageNet ResNet can be had offline, so the RGB CNN is pretrained on
simulator labels (``tinav.agent.pretrain_rgb``). ``AgentConfig.finetune_rgb`` trains it with the
policy instead (the ablation). The policy and the GCN train. The frozen parts run under
``torch.inference_mode``, and each view a decision uses is encoded once, batched over the rows.

A rollout (:meth:`WaypointAgent.rollout`, ``LowLevelAgent.rollout``) holds the per-row
memory of N agents acting together: the recurrent state, the previous action and, for the
low-level agents, the instruction encoded once per episode. Training and evaluation call the
same :meth:`~WaypointRollout.decide`; training adds the oracle's :meth:`~WaypointRollout.oracle`
and :meth:`~WaypointRollout.weights`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch

from tinav import timing
from tinav.agent.candidates import Camera, Candidates, propose, to_env_actions
from tinav.agent.cma import spatial
from tinav.agent.detect import Detector, DetectorConfig, scene_categories
from tinav.agent.encoders import RGBEncoder
from tinav.agent.erg import ERG, NODE_DIM, ERGDesign, candidate_columns, erg_nodes, label_embeddings
from tinav.agent.oracles import schedule_beta, waypoint_oracle
from tinav.agent.policy import GraphCMA, GraphCMAPlus, WaypointCMA
from tinav.agent.text import FEATURE_DIM, MiniLM
from tinav.envs.view import Privileged
from tinav.scene.categories import CATEGORY_NAMES


@dataclass
class AgentConfig:
    """What an agent is built from (a training run's model options; a checkpoint keeps them)."""

    model: str = "bg-cma"
    """The model name (see :mod:`tinav.agent.registry`)."""
    seed: int = 0
    """The training seed (the detector's noise is drawn from it)."""
    device: str = "cpu"
    """Torch device."""
    view_size: int = 64
    """Panorama view size in pixels."""
    max_candidates: int = 5
    """Candidate waypoints kept by NMS."""
    ablate_instruction: bool = False
    """Zero the instruction features."""
    ablate_rgb: bool = False
    """Zero the RGB features."""
    ablate_depth: bool = False
    """Zero the depth features in the policy."""
    detector: str = "semantic"
    """The ERG's detector: ``semantic`` (noisy) or ``oracle``."""
    label_embedding: bool = True
    """``O = ReLU(Z · D_lab)`` with MiniLM label embeddings (False: one-hot ``D_lab``)."""
    finetune_rgb: bool = False
    """Train the RGB CNN with the policy (False: it is frozen, as BG-CMA's ResNet)."""
    erg_anchor: bool = ERGDesign.anchor
    """Graph-CMA's ERG: ``Z ← Z + diag(q)``, ``O_u`` anchored on category u's label (:class:`ERGDesign`)."""
    erg_labels: str = ERGDesign.labels
    """Graph-CMA's ``D_lab``: ``sentence`` or ``centred`` (:class:`ERGDesign`)."""
    erg_mask: bool = ERGDesign.mask
    """Graph-CMA's object attentions over the detected categories only (:class:`ERGDesign`)."""
    erg_lg_on: str = ERGDesign.lg_on
    """What L_G acts on: ``hidden`` (``H_4``) or ``objects`` (``O``) (:class:`ERGDesign`)."""
    erg_scale: str = ERGDesign.scale
    """Graph-CMA's object attention scores: ``paper`` (unscaled) or ``scaled`` (:class:`ERGDesign`)."""

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> AgentConfig:
        """The agent options among a run's config entries (other entries are ignored).

        A config from before the ERG's design options (a checkpoint without ``erg_*`` entries) gets
        :meth:`ERGDesign.legacy`'s, the design it was trained with.
        """
        legacy = {f"erg_{k}": v for k, v in ERGDesign.legacy().as_dict().items()}
        return cls(**{**legacy, **{f.name: d[f.name] for f in fields(cls) if f.name in d}})

    def erg_design(self) -> ERGDesign:
        """The ERG design of these options."""
        return ERGDesign(anchor=self.erg_anchor, labels=self.erg_labels, mask=self.erg_mask, lg_on=self.erg_lg_on, scale=self.erg_scale)


@dataclass
class Decision:
    """One decision of N agents.

    Attributes:
        logits: ``(N, A)`` on the CPU: ``K + 1`` (candidates, then STOP) or the 4 actions.
        attention: the policy's attention weights (and ``"erg"``: ``O``, ``Z``, ``H`` for +ERG agents).
        nodes: ``(N, U, D)`` ERG nodes of this step (+ERG agents), else None.
        semmap: ``(N, cells, cells)`` the egocentric semantic map of this step (SASRA), else None.
        candidates: the waypoint candidates (waypoint agents), else None.
        features: the frozen encoders' ``(rgb, depth)`` cells (low-level agents), else None.
    """

    logits: torch.Tensor
    attention: dict
    nodes: np.ndarray | None = None
    candidates: Candidates | None = None
    features: tuple[torch.Tensor, torch.Tensor] | None = None
    semmap: np.ndarray | None = None


# ---------------------------------------------------------------------------------------------
# Shared pieces
# ---------------------------------------------------------------------------------------------
def frozen(module: torch.nn.Module) -> torch.nn.Module:
    """``module`` in eval mode with no gradients (BG-CMA freezes its encoders and predictor)."""
    module.eval()
    for p in module.parameters():
        p.requires_grad_(False)
    return module


def encode_frozen(module: torch.nn.Module, x: torch.Tensor, trainable: bool) -> torch.Tensor:
    """``module(x)``: with gradients when ``trainable``, else under ``torch.inference_mode``.

    A frozen module's output is copied out of inference mode: inference tensors cannot be saved for
    the backward pass of the trainable layers that follow.
    """
    if trainable:
        return module(x)
    with torch.inference_mode():
        y = module(x)
    return y.clone()


def used_view_features(encode, views: np.ndarray, cands: Candidates) -> torch.Tensor:
    """Features ``(N, K, D)`` of each candidate's view, encoding each used ``(row, view)`` once.

    Args:
        encode: maps ``(M, H, W, C)`` views to ``(M, D)`` features.
        views: ``(N, 12, H, W, C)`` panoramas.
        cands: the candidates; padded ones get zero features (the policy masks them).
    """
    n, k = cands.mask.shape
    used = np.zeros(views.shape[:2], dtype=bool)
    rows = np.repeat(np.arange(n), k)
    used[rows[cands.mask.ravel()], cands.view.ravel()[cands.mask.ravel()]] = True
    flat = np.flatnonzero(used.ravel())
    feats = encode(torch.from_numpy(views.reshape(-1, *views.shape[2:])[flat]))
    slot = np.zeros(used.size, dtype=np.int64)
    slot[flat] = np.arange(1, len(flat) + 1)  # 0: the zero row of padded candidates
    table = torch.cat([feats.new_zeros(1, feats.shape[1]), feats])
    pick = torch.from_numpy(np.where(cands.mask, slot[np.arange(n)[:, None] * views.shape[1] + cands.view], 0))
    return table[pick]


def text_features(minilm: MiniLM, episodes, progress: bool = True) -> dict[int, np.ndarray]:
    """MiniLM token features of each episode's instruction, by episode id (ids restart in every split)."""
    feats = minilm.tokens_many([e.instruction_text for e in episodes], progress=progress)
    return {e.episode_id: f for e, f in zip(episodes, feats)}


def batch_text(feats: dict[int, np.ndarray], ids) -> tuple[torch.Tensor, torch.Tensor]:
    """Pad the cached token features of episodes ``ids`` into ``(N, M, 384)`` and a mask.

    An episode missing from ``feats`` (a row idling after the queue ran out) gets one zero token.
    """
    arrs = [feats.get(int(i)) for i in ids]
    dim = next((a.shape[1] for a in arrs if a is not None), FEATURE_DIM)
    arrs = [a if a is not None else np.zeros((1, dim), np.float32) for a in arrs]
    m = max(len(a) for a in arrs)
    out = np.zeros((len(arrs), m, dim), np.float32)
    mask = np.zeros((len(arrs), m), bool)
    for k, a in enumerate(arrs):
        out[k, : len(a)] = a
        mask[k, : len(a)] = True
    return torch.from_numpy(out), torch.from_numpy(mask)


class InstructionCache:
    """Each row's encoded instruction ``C``, encoded once per episode (and again after an update frees the graph).

    The BiLSTM is the costliest part of a decision's forward and backward pass, so a decision
    encodes only the rows whose episode changed, as one batch, and reuses the others.

    Args:
        encode: the policy's instruction encoder, ``(B, M, 384)`` tokens and mask to ``(B, M, D)``.
        text_feats: MiniLM token features by episode id.
        n: rows.
    """

    def __init__(self, encode, text_feats: dict[int, np.ndarray], n: int, device: torch.device):
        self.encode, self.text_feats, self.device = encode, text_feats, device
        self.rows: list[torch.Tensor | None] = [None] * n
        self.ids = np.full(n, -1, dtype=np.int64)

    def __call__(self, ids) -> tuple[torch.Tensor, torch.Tensor]:
        """``C`` ``(N, M, D)`` of the rows' episodes ``ids``, zero-padded, and its mask ``(N, M)``."""
        ids = np.asarray(ids, dtype=np.int64)
        stale = np.flatnonzero((ids != self.ids) | np.array([r is None for r in self.rows]))
        if len(stale):
            text, mask = batch_text(self.text_feats, ids[stale])
            c = self.encode(text.to(self.device), mask.to(self.device))
            for j, i in enumerate(stale):
                self.rows[i] = c[j, : max(int(mask[j].sum()), 1)]
            self.ids[stale] = ids[stale]
        lengths = torch.tensor([len(r) for r in self.rows])
        c = torch.nn.utils.rnn.pad_sequence(self.rows, batch_first=True)
        return c, (torch.arange(c.shape[1])[None, :] < lengths[:, None]).to(self.device)

    def clear(self) -> None:
        """Forget every row (after an update: the encodings belong to the freed graph)."""
        self.rows = [None] * len(self.rows)


class CellEncoders:
    """The frozen depth CNN (the waypoint predictor's) and the RGB CNN (frozen unless ``finetune_rgb``), read as feature-map cells."""

    def _init_encoders(self, cfg: AgentConfig, predictor, spec) -> None:
        self.cfg, self.spec = cfg, spec
        self.device = torch.device(cfg.device)
        self.predictor = frozen(predictor).to(self.device)
        self.rgb = RGBEncoder(256).to(self.device)
        if not cfg.finetune_rgb:
            frozen(self.rgb)

    def cells(self, rgb_images: np.ndarray, depth_images: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, H, W, 3)`` uint8 and ``(B, H, W, 1)`` views → RGB ``(B, P, 128)`` and depth ``(B, P', 128)`` cells."""
        dev = self.device
        rgb = torch.from_numpy(rgb_images).to(dev).permute(0, 3, 1, 2).float() / 255.0 - 0.5
        depth = torch.from_numpy(depth_images).to(dev).permute(0, 3, 1, 2).float()
        with timing.section("rgb encoder"):
            r = encode_frozen(lambda x: spatial(self.rgb.net, x), rgb, self.cfg.finetune_rgb)
        with timing.section("depth encoder"):
            d = encode_frozen(lambda x: spatial(self.predictor.depth.net, x), depth, False)
        return r, d


class ERGPart:
    """The detector and the ERG (trainable GCN, frozen label embeddings) of the +ERG agents."""

    def _init_erg(self, cfg: AgentConfig, labels: np.ndarray | None, design: ERGDesign | None = None) -> None:
        """The ERG of ``design`` (None: :meth:`ERGDesign.legacy`, the low-level +ERG models')."""
        if labels is None and cfg.label_embedding:
            labels = label_embeddings(MiniLM())
        self.erg = ERG(labels if cfg.label_embedding else None, design=design).to(self.device)
        self._init_detector(cfg)

    def _init_detector(self, cfg: AgentConfig) -> None:
        self.detector = Detector(DetectorConfig(kind=cfg.detector, seed=cfg.seed))
        self._categories: dict[str, dict[int, int]] = {}  # by scene id (eval envs load their own scene objects)

    def _detect(self, view: Privileged, r: int, sem: np.ndarray, depth: np.ndarray, headings: np.ndarray) -> list:
        """Row ``r``'s detections in its views (noise keyed by its episode and step)."""
        scene = view.scene[r]
        cats = self._categories.get(scene.scene_id)
        if cats is None:
            cats = self._categories[scene.scene_id] = scene_categories(scene)
        return self.detector.detect(sem, depth, headings, cats, (view.episode[r].episode_id, view.steps[r]))

    def _nodes(self, view: Privileged, rows: np.ndarray, views, columns=None) -> np.ndarray:
        """Node matrices ``(N, U, D)``; ``views(i)`` gives row ``i``'s ``(semantic, depth in metres, headings)``.

        ``columns(i, detections)``, if given, adds ``(U, c)`` columns after ``D`` to row ``i``'s matrix.
        """
        out = []
        for i, r in enumerate(rows):
            det = self._detect(view, r, *views(i))
            x = erg_nodes(det)
            out.append(x if columns is None else np.concatenate([x, columns(i, det)], axis=1))
        return np.stack(out)


# ---------------------------------------------------------------------------------------------
# Waypoint agents
# ---------------------------------------------------------------------------------------------
class WaypointAgent:
    """The BG-CMA agent: frozen predictor, depth and RGB encoders (the RGB CNN trains with ``finetune_rgb``), trainable policy."""

    def __init__(self, cfg: AgentConfig, predictor, spec):
        self.cfg, self.spec = cfg, spec
        self.device = torch.device(cfg.device)
        self.predictor = frozen(predictor).to(self.device)
        self.rgb = self._new_rgb()
        self.policy = WaypointCMA(ablate_instruction=cfg.ablate_instruction, ablate_rgb=cfg.ablate_rgb, ablate_depth=cfg.ablate_depth)
        self.policy.to(self.device)
        self.params = self._rgb_params() + list(self.policy.parameters())

    def _new_rgb(self) -> RGBEncoder:
        rgb = RGBEncoder(256).to(self.device)
        return rgb if self.cfg.finetune_rgb else frozen(rgb)

    def _rgb_params(self) -> list:
        return list(self.rgb.parameters()) if self.cfg.finetune_rgb else []

    teacher_beta = staticmethod(schedule_beta)

    def state_dict(self) -> dict:
        return {"rgb": self.rgb.state_dict(), "policy": self.policy.state_dict(), "predictor": self.predictor.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        self.rgb.load_state_dict(d["rgb"])
        self.policy.load_state_dict(d["policy"])
        self.predictor.load_state_dict(d["predictor"])

    def rollout(self, n: int, text_feats: dict[int, np.ndarray]) -> WaypointRollout:
        """A rollout of ``n`` rows reading instructions from ``text_feats``."""
        return WaypointRollout(self, n, text_feats)

    def _inputs(self, obs, cands, c, text_mask):
        """The policy's first inputs: ``C``, its mask, the fused candidates ``V`` and their mask."""
        dev = self.device
        n = len(cands.mask)
        with timing.section("rgb encoder"):
            rgb_f = used_view_features(lambda x: encode_frozen(self.rgb, x.to(dev), self.cfg.finetune_rgb), obs["rgb"], cands)
        with timing.section("depth encoder"):
            if cands.depth_features is not None:  # the predictor's, computed while it proposed the candidates
                feats = cands.depth_features.to(dev)
            else:
                with torch.inference_mode():
                    d = torch.as_tensor(obs["depth"], dtype=torch.float32, device=dev)
                    feats = self.predictor.depth(d.reshape(-1, *d.shape[2:])).reshape(n, d.shape[1], -1)
            depth_f = feats[torch.arange(n)[:, None], torch.from_numpy(cands.view)].clone()
        v = self.policy.candidates(rgb_f, depth_f, torch.from_numpy(cands.heading).float().to(dev))
        return c, text_mask.to(dev), v, torch.from_numpy(cands.mask).to(dev)

    def encode(self, text, text_mask):
        """Instruction features ``C`` ``(N, M, 256)`` (:class:`InstructionCache` encodes each episode's once)."""
        return self.policy.text(text.to(self.device), text_mask.to(self.device))

    def step(self, obs, cands, c, text_mask, prev_heading, h, not_done, nodes=None):
        """Logits ``(N, K + 1)``, the new state and the attention weights for one decision of N agents.

        ``c`` is :meth:`encode`'s output for the rows' instructions; ``nodes``: unused.
        """
        dev = self.device
        logits, h, attn = self.policy(*self._inputs(obs, cands, c, text_mask), prev_heading.to(dev), h.to(dev), not_done.to(dev))
        return logits.cpu(), h, attn


class GraphAgent(WaypointAgent, ERGPart):
    """Graph-CMA: BG-CMA's agent plus the detector and the ERG (trainable GCN, frozen label embeddings)."""

    def __init__(self, cfg: AgentConfig, predictor, spec, labels: np.ndarray | None = None):
        # BG-CMA's RGB encoder and policy are drawn first and then replaced: the draws keep the
        # torch RNG where the runs of benchmark v1 had it, so their seeds reproduce.
        super().__init__(cfg, predictor, spec)
        design = cfg.erg_design()
        self._init_erg(cfg, labels, design)
        self.rgb = self._new_rgb()
        self.policy = self.policy_class(
            object_dim=self.erg.out_dim,
            object_mask=design.mask,
            object_scaled=design.scale == "scaled",
            ablate_instruction=cfg.ablate_instruction,
            ablate_rgb=cfg.ablate_rgb,
            ablate_depth=cfg.ablate_depth,
        ).to(self.device)
        self.params = self._rgb_params() + list(self.policy.parameters()) + list(self.erg.parameters())

    policy_class = GraphCMA
    per_candidate = False
    """Whether the node matrices carry each candidate view's confidences after ``D`` (``graph-cma+``)."""

    def state_dict(self) -> dict:
        return {**super().state_dict(), "erg": self.erg.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        super().load_state_dict(d)
        self.erg.load_state_dict(d["erg"])

    def nodes(self, view: Privileged, rows: np.ndarray, obs, cands) -> np.ndarray:
        """Algorithm 1's node matrices ``(N, U, D)`` from the detections in each row's candidate views."""
        scale = view.sensors.max_depth if view.sensors.normalize_depth else 1.0

        def views(i):
            valid = np.flatnonzero(cands.mask[i])
            v = cands.view[i, valid]
            return obs["semantic"][i, v], obs["depth"][i, v, ..., 0] * scale, cands.heading[i, valid]

        k = cands.mask.shape[1]

        def columns(i, det):
            return candidate_columns(det, np.flatnonzero(cands.mask[i]), k)

        return self._nodes(view, rows, views, columns if self.per_candidate else None)

    def step(self, obs, cands, c, text_mask, prev_heading, h, not_done, nodes=None):
        """As :meth:`WaypointAgent.step` with the ERG of ``nodes``; the attention weights add ``"erg"`` (``O``, ``Z``, ``H``)."""
        dev = self.device
        x = torch.from_numpy(nodes).to(dev)
        with timing.section("ERG (GCN)"):
            erg = self.erg(x)
        inputs = self._inputs(obs, cands, c, text_mask)
        per_cand = x[..., NODE_DIM:].transpose(1, 2) if self.per_candidate else None
        logits, h, attn = self.policy(*inputs, prev_heading.to(dev), h.to(dev), not_done.to(dev), erg["O"], erg["detected"], per_cand)
        return logits.cpu(), h, {**attn, "erg": erg}


class GraphPlusAgent(GraphAgent):
    """``graph-cma+``: Graph-CMA whose candidates' logits add their own views' objects, weighted by ``Ô``'s attention.

    Beyond the paper (:class:`tinav.agent.policy.GraphCMAPlus`); its node matrices carry each candidate
    view's confidences after ``D`` (:func:`tinav.agent.erg.candidate_columns`).
    """

    policy_class = GraphCMAPlus
    per_candidate = True


class WaypointRollout:
    """N waypoint agents acting together: the GRU state and the previous decision's heading per row."""

    def __init__(self, agent: WaypointAgent, n: int, text_feats: dict[int, np.ndarray]):
        self.agent, self.text_feats = agent, text_feats
        self.h = torch.zeros(n, agent.policy.hidden, device=agent.device)
        self.prev = torch.zeros(n)
        self.cands: Candidates | None = None
        self.text = InstructionCache(agent.encode, text_feats, n, agent.device)

    def decide(self, view: Privileged, obs, info, fresh: np.ndarray) -> Decision:
        """Score the candidates and STOP for every row (``fresh``: rows at their episode's first step)."""
        agent, n = self.agent, len(fresh)
        with timing.section("waypoint predictor + NMS"):
            cands = propose(agent.predictor, obs["depth"], agent.cfg.max_candidates, Camera.of(view.sensors))
        with timing.section("instruction encoder"):
            c, tmask = self.text(info["episode_id"])
        f = torch.from_numpy(fresh)
        self.prev = torch.where(f, torch.zeros(n), self.prev)
        with timing.section("detector + ERG nodes"):
            nodes = agent.nodes(view, np.arange(n), obs, cands) if agent.spec.with_erg else None
        with timing.section("policy forward"):
            logits, self.h, attn = agent.step(obs, cands, c, tmask, self.prev, self.h, (~f).float(), nodes)
        self.cands = cands
        return Decision(logits, attn, nodes, cands)

    def oracle(self, view: Privileged, rows: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """BG-CMA's oracle choice over the last decision's candidates (``K`` = STOP)."""
        return waypoint_oracle(view, rows, self.cands)

    def weights(self, target: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """Per-row loss weights: BG-CMA's cross-entropy weighs every decision alike."""
        return np.ones(len(target))

    @staticmethod
    def aux_loss(decision: Decision, w: torch.Tensor) -> float:
        """What the loss adds to the choice's cross-entropy: nothing (a candidate fixes the whole move)."""
        return 0.0

    def act(self, choice: np.ndarray) -> dict[str, np.ndarray]:
        """The env actions of the chosen indices; remembers each row's chosen heading for the next decision."""
        cands, n = self.cands, len(choice)
        k = cands.mask.shape[1]
        self.prev = torch.from_numpy(np.where(choice >= k, 0.0, cands.heading[np.arange(n), np.minimum(choice, k - 1)])).float()
        return to_env_actions(cands, choice)

    def explain(self, decision: Decision, choice: np.ndarray) -> dict:
        """What the demo and the reports show of a decision."""
        out = {"candidates": decision.candidates, "choice": choice, "attention": decision.attention}
        if "objects" in decision.attention:
            out["erg"] = {
                "labels": list(CATEGORY_NAMES),
                "beta": decision.attention["objects"].cpu().numpy(),
                "text_keyed": decision.attention["objects_text"].cpu().numpy(),
                "nodes": decision.nodes,
            }
        return out

    @staticmethod
    def idle(actions: dict[str, np.ndarray], rows: np.ndarray) -> dict[str, np.ndarray]:
        """Make ``rows`` STOP (rows with no episode left to play)."""
        actions["stop"][rows] = 1
        return actions

    def detach(self) -> None:
        """Cut the graph after an update (truncated backpropagation through time); the instructions are encoded again."""
        self.h = self.h.detach()
        self.text.clear()
