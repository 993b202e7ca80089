"""The agents: encoders, predictor, policy and ERG put together, and their decision step.

Two families, by action level (which model is which is :mod:`tinav.agent.registry`'s to say):

- :class:`WaypointAgent` (BG-CMA) and :class:`GraphAgent` (Graph-CMA: BG-CMA with the detector
  and the ERG) choose among the waypoint predictor's candidates, or STOP, in
  ``tinav/VLNCE-Waypoint-v0``;
- :class:`LowLevelAgent` (CMA and LAW, each with or without the ERG) chooses one of VLN-CE's four
  actions in ``tinav/VLNCE-v0``.

In every agent the waypoint predictor and its depth CNN are frozen, and so is the RGB CNN, as
BG-CMA freezes its ResNets: no ImageNet ResNet can be had offline, so the RGB CNN is pretrained on
simulator labels (``tinav.agent.pretrain_rgb``). ``AgentConfig.finetune_rgb`` trains it with the
policy instead (the ablation). The policy and the GCN train. The frozen parts run under
``torch.inference_mode``, and each view a decision uses is encoded once, batched over the rows.

A rollout (:meth:`WaypointAgent.rollout`, :meth:`LowLevelAgent.rollout`) holds the per-row
memory of N agents acting together: the recurrent state, the previous action and, for the
low-level agents, the instruction encoded once per episode. Training and evaluation call the
same :meth:`~WaypointRollout.decide`; training adds the oracle's :meth:`~WaypointRollout.oracle`
and :meth:`~WaypointRollout.weights`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch

from tinav import timing
from tinav.actions import STOP, wrap_angles
from tinav.agent.candidates import Camera, Candidates, propose, to_env_actions
from tinav.agent.cma import CMAPolicy, spatial
from tinav.agent.detect import Detector, DetectorConfig, scene_categories
from tinav.agent.encoders import RGBEncoder
from tinav.agent.erg import ERG, NODE_DIM, ERGDesign, candidate_columns, erg_nodes, label_embeddings
from tinav.agent.oracles import ORACLE_STOP_DISTANCE, FollowerOracle, dagger_beta, inflection_weights, schedule_beta, waypoint_oracle
from tinav.agent.policy import GraphCMA, GraphCMAPlus, WaypointCMA
from tinav.agent.sasra import SASRAPolicy
from tinav.agent.semmap import SemanticMapper, pixel_labels
from tinav.agent.text import FEATURE_DIM, MiniLM
from tinav.agent.wpn import DISTANCES, OFFSET_LIMIT, PANO_ANGLE, WaypointPredictionNet, from_bins, to_bins
from tinav.agent.wpn import STOP as STOP_CHOICE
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


class _CellEncoders:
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


class _ERGPart:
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


class GraphAgent(WaypointAgent, _ERGPart):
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


class WPNAgent(_CellEncoders):
    """Waypoint Models' agent (:mod:`tinav.agent.wpn`): the frozen RGB and depth CNNs over the 12 views, and the WPN.

    It acts in ``tinav/VLNCE-Waypoint-v0`` like BG-CMA, but predicts its own waypoint (a view or STOP, a
    distance bin and an offset) instead of choosing among the predictor's candidates. Its oracle
    (:meth:`WPNRollout.oracle`) is the point on the geodesic to the goal at most 2.75 m ahead and in
    straight sight, or STOP within 1.5 m of the goal (BG-CMA's stop rule); the loss is the choice's
    cross-entropy plus, for a view, its distance bin's cross-entropy and the offset's L1 error.
    """

    def __init__(self, cfg: AgentConfig, predictor, spec):
        self._init_encoders(cfg, predictor, spec)
        self.policy = WaypointPredictionNet(
            ablate_instruction=cfg.ablate_instruction, ablate_rgb=cfg.ablate_rgb, ablate_depth=cfg.ablate_depth
        )
        self.policy.to(self.device)
        self.params = (list(self.rgb.parameters()) if cfg.finetune_rgb else []) + list(self.policy.parameters())

    teacher_beta = staticmethod(schedule_beta)
    state_dict = WaypointAgent.state_dict
    load_state_dict = WaypointAgent.load_state_dict
    encode = WaypointAgent.encode

    def rollout(self, n: int, text_feats: dict[int, np.ndarray]) -> WPNRollout:
        """A rollout of ``n`` rows reading instructions from ``text_feats``."""
        return WPNRollout(self, n, text_feats)

    def features(self, obs) -> tuple[torch.Tensor, torch.Tensor]:
        """The frozen encoders' cells of every view: RGB and depth ``(N, 12, P, 128)``."""
        n, v = obs["rgb"].shape[:2]
        r, d = self.cells(obs["rgb"].reshape(n * v, *obs["rgb"].shape[2:]), obs["depth"].reshape(n * v, *obs["depth"].shape[2:]))
        return r.reshape(n, v, *r.shape[1:]), d.reshape(n, v, *d.shape[1:])


class WPNRollout:
    """N WPN agents acting together: the GRU states, the previous waypoint and view, and the last prediction."""

    def __init__(self, agent: WPNAgent, n: int, text_feats: dict[int, np.ndarray]):
        self.agent = agent
        self.state = agent.policy.initial_state(n)
        self.prev_wp = torch.zeros(n, 4)
        self.prev_view = torch.full((n,), -1, dtype=torch.long)
        self.text = InstructionCache(agent.encode, text_feats, n, agent.device)
        self.out: dict[str, torch.Tensor] | None = None
        self.target: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # the oracle's (choice, distance bin, offset)

    def decide(self, view: Privileged, obs, info, fresh: np.ndarray) -> Decision:
        """Score the 12 views and STOP for every row, with each view's distance and offset."""
        agent = self.agent
        with timing.section("instruction encoder"):
            c, tmask = self.text(info["episode_id"])
        f = torch.from_numpy(fresh)
        self.prev_view = torch.where(f, torch.full_like(self.prev_view, -1), self.prev_view)
        rgb, depth = agent.features(obs)
        dev = agent.device
        with timing.section("policy forward"):
            self.out, self.state, attn = agent.policy(
                c, tmask.to(dev), rgb, depth, self.prev_wp.to(dev), self.prev_view.to(dev), self.state, (~f).float().to(dev)
            )
        self.target = None
        return Decision(self.out["choice"].cpu(), attn)

    def oracle(self, view: Privileged, rows: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """The oracle's choice per row (``12`` = STOP); its distance bins and offsets are kept for the loss and the move."""
        n = len(rows)
        heading, distance = np.zeros(n), np.zeros(n)
        stop = np.ones(n, dtype=bool)
        for i, r in enumerate(rows):
            field = view.field[r]
            if field is None or view.distance[r] < ORACLE_STOP_DISTANCE:
                continue
            p, pos = field.next_point(view.position[r], lookahead=float(DISTANCES[-1])), view.position[r]
            dx, dz = p[0] - pos[0], p[2] - pos[2]
            # heading 0 looks along -z, positive turns left
            heading[i] = wrap_angles(np.array([math.atan2(-dx, -dz) - float(view.heading[r])]))[0]
            distance[i], stop[i] = math.hypot(dx, dz), False
        view, k, offset = to_bins(heading, distance)
        choice = np.where(stop, STOP_CHOICE, view)
        self.target = (choice, k, offset)
        return choice

    @staticmethod
    def weights(target: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """Every decision weighs alike."""
        return np.ones(len(target))

    def aux_loss(self, decision: Decision, w: torch.Tensor) -> torch.Tensor | float:
        """The oracle's view's distance-bin cross-entropy and offset L1 (in units of the offset's range), ``w``-weighted."""
        choice, k, offset = self.target
        rows = np.flatnonzero(choice != STOP_CHOICE)
        if len(rows) == 0:
            return 0.0
        v = torch.from_numpy(choice[rows])
        r = torch.from_numpy(rows)
        ce = torch.nn.functional.cross_entropy(self.out["distance"][r, v].cpu(), torch.from_numpy(k[rows]), reduction="none")
        l1 = (self.out["offset"][r, v].cpu() - torch.from_numpy(offset[rows]).float()).abs() / OFFSET_LIMIT
        return ((ce + l1) * w[r]).sum() / w.sum().clamp(min=1.0)

    def act(self, choice: np.ndarray) -> dict[str, np.ndarray]:
        """The env actions of the chosen views (``12`` = STOP); remembers the waypoint for the next decision.

        A view moves by its predicted distance bin and offset, or by the oracle's where the oracle was
        asked this decision and the chosen view is its own.
        """
        n = len(choice)
        stop = choice == STOP_CHOICE
        view = np.where(stop, 0, choice)
        out = self.out
        k = out["distance"][np.arange(n), view].argmax(-1).cpu().numpy()
        offset = out["offset"][np.arange(n), view].detach().cpu().numpy().astype(np.float64)
        if self.target is not None:
            t_choice, t_k, t_offset = self.target
            mine = t_choice == choice
            k, offset = np.where(mine, t_k, k), np.where(mine, t_offset, offset)
        heading, distance = from_bins(view, k, offset)
        heading, distance = np.where(stop, 0.0, heading), np.where(stop, 0.0, distance)
        a = view * PANO_ANGLE
        self.prev_wp = torch.from_numpy(np.stack([np.sin(a), np.cos(a), offset, distance], 1) * ~stop[:, None]).float()
        self.prev_view = torch.from_numpy(np.where(stop, -1, view)).long()
        return {"stop": stop.astype(np.int64), "heading": heading.astype(np.float32), "distance": distance.astype(np.float32)}

    @staticmethod
    def explain(decision: Decision, choice: np.ndarray) -> dict:
        """What the demo and the reports show of a decision."""
        return {"choice": choice, "attention": decision.attention}

    idle = staticmethod(WaypointRollout.idle)

    def detach(self) -> None:
        """Cut the graph after an update; the instructions are encoded again at the next decision."""
        self.state = self.state.detach()
        self.text.clear()


# ---------------------------------------------------------------------------------------------
# Low-level agents
# ---------------------------------------------------------------------------------------------
class LowLevelAgent(_ERGPart, _CellEncoders):
    """A low-level agent: the predictor's frozen depth CNN, the RGB CNN and the policy.

    The policy is VLN-CE's CMA (with the ERG for +ERG), or SASRA's over its semantic map.
    """

    def __init__(self, cfg: AgentConfig, predictor, spec, labels: np.ndarray | None = None):
        self._init_encoders(cfg, predictor, spec)
        if spec.with_erg:
            self._init_erg(cfg, labels)
        ablate = {"ablate_instruction": cfg.ablate_instruction, "ablate_rgb": cfg.ablate_rgb, "ablate_depth": cfg.ablate_depth}
        if spec.semantic_map:
            self._init_detector(cfg)
            self.policy = SASRAPolicy(**ablate)
        else:
            self.policy = CMAPolicy(**ablate, object_dim=self.erg.out_dim if spec.with_erg else None)
        self.policy.to(self.device)
        rgb_params = list(self.rgb.parameters()) if cfg.finetune_rgb else []
        self.params = rgb_params + list(self.policy.parameters()) + (list(self.erg.parameters()) if spec.with_erg else [])

    teacher_beta = staticmethod(dagger_beta)

    def state_dict(self) -> dict:
        d = {"rgb": self.rgb.state_dict(), "policy": self.policy.state_dict(), "predictor": self.predictor.state_dict()}
        return {**d, "erg": self.erg.state_dict()} if self.spec.with_erg else d

    def load_state_dict(self, d: dict) -> None:
        self.rgb.load_state_dict(d["rgb"])
        self.policy.load_state_dict(d["policy"])
        self.predictor.load_state_dict(d["predictor"])
        if self.spec.with_erg:
            self.erg.load_state_dict(d["erg"])

    def rollout(self, n: int, text_feats: dict[int, np.ndarray]) -> LowLevelRollout:
        """A rollout of ``n`` rows reading instructions from ``text_feats``."""
        return LowLevelRollout(self, n, text_feats)

    def nodes(self, view: Privileged, rows: np.ndarray, obs) -> np.ndarray:
        """The ERG nodes of each row's current view (heading 0)."""
        scale = view.sensors.max_depth if view.sensors.normalize_depth else 1.0
        return self._nodes(view, rows, lambda i: (obs["semantic"][i][None], obs["depth"][i, ..., 0][None] * scale, np.zeros(1)))

    def semantic_map(self, view: Privileged, rows: np.ndarray, obs, mapper: SemanticMapper, fresh: np.ndarray) -> np.ndarray:
        """SASRA's egocentric maps ``(N, cells, cells)`` uint8 after each row's current view (a map resets where ``fresh``)."""
        scale = view.sensors.max_depth if view.sensors.normalize_depth else 1.0
        out = np.zeros((len(rows), mapper.cells, mapper.cells), np.uint8)
        for i, r in enumerate(rows):
            if view.episode[r] is None:
                continue
            scene = view.scene[r]
            if fresh[i] or mapper.grids[i] is None:
                mapper.reset(i, scene.width, scene.depth)
            sem, depth = obs["semantic"][i], obs["depth"][i, ..., 0] * scale
            labels = pixel_labels(sem, self._detect(view, r, sem[None], depth[None], np.zeros(1)))
            mapper.update(i, depth, labels, view.position[r], float(view.heading[r]))
            out[i] = mapper.egocentric(i, view.position[r], float(view.heading[r]))
        return out

    def encode(self, text, text_mask):
        """Instruction features ``C`` ``(N, M, 256)``: encode once per episode, reuse every step."""
        return self.policy.text(text.to(self.device), text_mask.to(self.device))

    def features(self, obs) -> tuple[torch.Tensor, torch.Tensor]:
        """The frozen encoders' feature-map cells of each row's view: RGB ``(N, P, 128)`` and depth ``(N, P', 128)``.

        What a feature store (``tinav.agent.store``) keeps of a frame; with ``finetune_rgb`` the RGB
        cells carry gradients.
        """
        return self.cells(obs["rgb"], obs["depth"])

    def step(self, obs, c, text_mask, prev_action, state, not_done, nodes=None, semmap=None):
        """Logits ``(N, 4)``, the new state and the attention weights for one step of N agents.

        ``c`` is :meth:`encode`'s output for the rows' instructions; ``nodes`` (+ERG) :meth:`nodes`',
        ``semmap`` (SASRA) :meth:`semantic_map`'s.
        """
        return self.step_features(self.features(obs), c, text_mask, prev_action, state, not_done, nodes, semmap)

    def step_features(self, feats, c, text_mask, prev_action, state, not_done, nodes=None, semmap=None):
        """:meth:`step` from :meth:`features`' ``(rgb, depth)`` cells instead of the observations (a store's frames)."""
        dev = self.device
        r, d = (f.to(dev).float() for f in feats)
        if self.spec.semantic_map:
            m = torch.as_tensor(np.asarray(semmap, np.int64)).to(dev)
            logits, state, attn = self.policy(c, text_mask.to(dev), r, d, prev_action.to(dev), state.to(dev), not_done.to(dev), m)
            return logits.cpu(), state, attn
        with timing.section("ERG (GCN)"):
            erg = self.erg(torch.as_tensor(nodes).to(dev)) if self.spec.with_erg else None
        objects = erg["O"] if erg is not None else None
        logits, state, attn = self.policy(c, text_mask.to(dev), r, d, prev_action.to(dev), state.to(dev), not_done.to(dev), objects)
        if erg is not None:
            attn["erg"] = erg
        return logits.cpu(), state, attn


class LowLevelRollout:
    """N low-level agents acting together: the GRU states, the previous action and the encoded instructions."""

    def __init__(self, agent: LowLevelAgent, n: int, text_feats: dict[int, np.ndarray]):
        self.agent, self.text_feats = agent, text_feats
        self.state = agent.policy.initial_state(n).to(agent.device)
        self.prev = torch.zeros(n, dtype=torch.long)
        self.prev_oracle = np.full(n, -1)
        self.text = InstructionCache(agent.encode, text_feats, n, agent.device)
        self.follow = FollowerOracle(along_path=agent.spec.along_path)
        self.mapper: SemanticMapper | None = None  # SASRA's maps, one per row, made with the env's camera

    def semantic_map(self, view: Privileged, obs, fresh: np.ndarray) -> np.ndarray:
        """SASRA's egocentric maps after this step's views (call once per step: each call adds the views)."""
        if self.mapper is None:
            self.mapper = SemanticMapper(len(fresh), Camera.of(view.sensors))
        with timing.section("detector + semantic map"):
            return self.agent.semantic_map(view, np.arange(len(fresh)), obs, self.mapper, fresh)

    def decide(self, view: Privileged, obs, info, fresh: np.ndarray) -> Decision:
        """Score the four actions for every row (``fresh``: rows at their episode's first step)."""
        agent = self.agent
        with timing.section("detector + ERG nodes"):
            nodes = agent.nodes(view, np.arange(len(fresh)), obs) if agent.spec.with_erg else None
        semmap = self.semantic_map(view, obs, fresh) if agent.spec.semantic_map else None
        return self.decide_features(agent.features(obs), info["episode_id"], fresh, nodes, semmap)

    def decide_features(
        self, feats, episode_ids, fresh: np.ndarray, nodes: np.ndarray | None = None, semmap: np.ndarray | None = None
    ) -> Decision:
        """:meth:`decide` from the encoders' ``(rgb, depth)`` cells (:meth:`LowLevelAgent.features`, or a store's)."""
        # The instruction is encoded when a row's episode changes or an update freed the graph,
        # not at every step (VLN-CE encodes it once per rollout).
        with timing.section("instruction encoder"):
            c, tmask = self.text(episode_ids)
        f = torch.from_numpy(np.asarray(fresh))
        self.prev = torch.where(f, torch.zeros_like(self.prev), self.prev)
        with timing.section("policy forward"):
            logits, self.state, attn = self.agent.step_features(feats, c, tmask, self.prev, self.state, (~f).float(), nodes, semmap)
        return Decision(logits, attn, nodes, features=feats, semmap=semmap)

    def oracle(self, view: Privileged, rows: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """The follower's action per row: to the goal (CMA) or along the reference path (LAW)."""
        return self.follow(view, rows, fresh)

    def weights(self, target: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """VLN-CE's inflection weights: 3.2 where the oracle's action changes or an episode starts, else 1."""
        previous = np.where(fresh, -1, self.prev_oracle)
        self.prev_oracle = target
        return inflection_weights(target, previous)

    aux_loss = staticmethod(WaypointRollout.aux_loss)

    def act(self, choice: np.ndarray) -> np.ndarray:
        """The env actions (the choices themselves); remembers them for the next step."""
        choice = np.asarray(choice)
        self.prev = torch.from_numpy(choice + 1)
        return choice

    @staticmethod
    def explain(decision: Decision, choice: np.ndarray) -> dict:
        """What the demo and the reports show of a step (and SASRA's map)."""
        return {"attention": decision.attention, **({"semmap": decision.semmap} if decision.semmap is not None else {})}

    @staticmethod
    def idle(actions: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Make ``rows`` STOP (rows with no episode left to play)."""
        actions[rows] = STOP
        return actions

    def detach(self) -> None:
        """Cut the graph after an update; the instructions are encoded again at the next step."""
        self.state = self.state.detach()
        self.text.clear()
