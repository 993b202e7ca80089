"""Training by imitation: ``python -m tinav.train --model {cma,bg-cma} --data DATA --out RUN``.

- ``bg-cma``: BG-CMA in ``tinav/VLNCE-Waypoint-v0``. The waypoint predictor is pretrained first
  (``tinav.agent.pretrain``, unless ``--predictor`` names one); the policy learns from BG-CMA's
  oracle (STOP within 1.5 m, else the candidate geodesically closest to the goal) with schedule
  sampling, ``β = 0.75^(epoch // 5 + 1)``.
- ``cma``: VLN-CE's low-level CMA in ``tinav/VLNCE-v0`` (``tinav.agent.cma``): the
  shortest-path follower as oracle, inflection-weighted cross-entropy and DAgger with
  ``β = 0.75^epoch``. Its frozen depth encoder is the waypoint predictor's.

Both train online: the N rows of one vector env act (the oracle's action with probability β,
else the policy's), and every ``chunk`` steps the loss of those steps is backpropagated through
them (truncated BPTT). The visual encoders: RGB is a small CNN trained with the policy (no
pretrained ResNet can be had offline), depth is the predictor's CNN, frozen.

Determinism and resume: every epoch re-seeds its environments and its sampling from
``(seed, epoch, rank)``, and a checkpoint is written atomically after each epoch with the model,
the optimizer and the epoch, so ``--resume`` continues exactly where the last epoch ended.

Scale-out: under ``torchrun --nproc_per_node N`` each rank owns its own vector env and seeds;
gradients are averaged across ranks after every backward (what DDP does; gloo on CPU, nccl on
CUDA) and rank 0 evaluates, logs and writes checkpoints.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import tyro


@dataclass
class Preset:
    """Sizes of a training run."""

    epochs: int
    steps_per_epoch: int
    num_envs: int
    eval_episodes: int


PRESETS = {
    "bg-cma": {
        "quick": Preset(epochs=2, steps_per_epoch=6, num_envs=2, eval_episodes=4),
        "demo": Preset(epochs=3, steps_per_epoch=150, num_envs=8, eval_episodes=24),
        "default": Preset(epochs=15, steps_per_epoch=400, num_envs=8, eval_episodes=200),
    },
    "graph-cma": {
        "quick": Preset(epochs=2, steps_per_epoch=6, num_envs=2, eval_episodes=4),
        "demo": Preset(epochs=3, steps_per_epoch=150, num_envs=8, eval_episodes=24),
        "default": Preset(epochs=15, steps_per_epoch=400, num_envs=8, eval_episodes=200),
    },
    # Low-level episodes are ~10x longer in steps than waypoint ones.
    "cma": {
        "quick": Preset(epochs=2, steps_per_epoch=12, num_envs=2, eval_episodes=2),
        "demo": Preset(epochs=2, steps_per_epoch=400, num_envs=8, eval_episodes=12),
        "default": Preset(epochs=10, steps_per_epoch=2500, num_envs=8, eval_episodes=100),
    },
}


@dataclass
class TrainConfig:
    """Imitation learning of a VLN-CE agent in tinav."""

    data: Path
    """Dataset folder (``python -m tinav.data generate``)."""
    out: Path
    """Run folder: checkpoints, ``log.jsonl``, ``curve.png``."""
    model: Literal["cma", "law", "cma+erg", "law+erg", "bg-cma", "graph-cma"] = "bg-cma"
    """Which agent: VLN-CE's low-level CMA, LAW (CMA with a reference-path oracle), either with the ERG,
    BG-CMA over predicted waypoints, or Graph-CMA (BG-CMA with the ERG)."""
    preset: Literal["default", "demo", "quick"] = "default"
    """Run size (``demo``: a few minutes, for ``make demo``; ``quick``: a smoke run of seconds)."""
    seed: int = 0
    """Seed of everything."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device."""
    view_size: int = 64
    """Panorama view size in pixels."""
    max_candidates: int = 5
    """Candidate waypoints kept by NMS (the Graph-CMA paper: 6)."""
    lr: float = 2.5e-4
    """Adam learning rate (VLN-CE's)."""
    chunk: int | None = None
    """Steps per update (truncated backpropagation through time); default 10 (bg-cma), 25 (cma)."""
    predictor: Path | None = None
    """Pretrained waypoint predictor (``python -m tinav.agent.pretrain``); None: pretrain it first."""
    rgb_init: Path | None = None
    """RGB encoder from ``python -m tinav.agent.pretrain_rgb``, fine-tuned with the policy; None: trained from scratch."""
    ablate_instruction: bool = False
    """Train without the instruction."""
    ablate_rgb: bool = False
    """Train without RGB."""
    ablate_depth: bool = False
    """Train without depth features in the policy."""
    detector: Literal["semantic", "oracle"] = "semantic"
    """Graph-CMA's detector: the noisy one built from the semantic sensor, or the noiseless oracle."""
    lambda_g: float = 1.0
    """Weight of Graph-CMA's consistency loss L_G (0: without L_G)."""
    tau: float = 0.1
    """Temperature of L_G."""
    label_embedding: bool = True
    """Graph-CMA's ``O = ReLU(Z · D_lab)`` with MiniLM label embeddings (False: one-hot ``D_lab``)."""
    resume: bool = False
    """Continue from ``out/last.pt``."""
    epochs: int | None = None
    """Override the preset's number of epochs."""
    threads: int | None = None
    """Taichi and torch threads (default: every core)."""
    sizes: Preset = field(init=False)

    def __post_init__(self) -> None:
        """Derive the run sizes from the preset."""
        self.sizes = PRESETS["cma" if self.model in LOW_LEVEL else self.model][self.preset]
        if self.chunk is None:
            self.chunk = 25 if self.model in LOW_LEVEL else 10
        if self.epochs is not None:
            if self.epochs < 1:
                raise ValueError(f"--epochs must be >= 1, got {self.epochs}")
            self.sizes = Preset(self.epochs, self.sizes.steps_per_epoch, self.sizes.num_envs, self.sizes.eval_episodes)


# ---------------------------------------------------------------------------------------------
# Plumbing
# ---------------------------------------------------------------------------------------------
LOW_LEVEL = ("cma", "law", "cma+erg", "law+erg")
# What a resumed run must share with its checkpoint to continue it exactly.
RESUME_KEYS = (
    "model", "preset", "seed", "view_size", "max_candidates", "lr", "chunk", "ablate_instruction", "ablate_rgb", "ablate_depth",
    "detector", "lambda_g", "tau", "label_embedding",
)  # fmt: skip
WITH_ERG = ("cma+erg", "law+erg", "graph-cma")


def _atomic_torch_save(obj, path: Path) -> None:
    import torch

    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    tmp.replace(path)


def _text_features(minilm, episodes, progress: bool = True) -> dict[int, np.ndarray]:
    feats = minilm.tokens_many([e.instruction_text for e in episodes], progress=progress)
    return {e.episode_id: f for e, f in zip(episodes, feats)}


def _batch_text(feats: dict[int, np.ndarray], ids) -> tuple:
    from tinav.agent.actors import batch_text

    return batch_text(feats, ids)


class Dist:
    """This process's place in a ``torchrun`` job (rank 0 of 1 without one).

    Gradients are averaged over ranks after each backward, in one flat ``all_reduce`` (what DDP
    does, without hooking the forward: an update spans many forward calls of several modules).
    """

    def __init__(self, device: str):
        import os

        import torch.distributed as dist

        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.dist = dist
        self.device = device
        if device == "cuda" and "LOCAL_RANK" in os.environ:
            import torch

            torch.cuda.set_device(int(os.environ["LOCAL_RANK"]))  # one GPU per rank
        if self.world > 1 and not dist.is_initialized():
            from datetime import timedelta

            # Long: the other ranks wait while rank 0 pretrains the predictor or evaluates.
            dist.init_process_group("nccl" if device == "cuda" else "gloo", timeout=timedelta(hours=6))

    @property
    def main(self) -> bool:
        return self.rank == 0

    def broadcast(self, params: list) -> None:
        """Give every rank rank 0's parameters."""
        if self.world > 1:
            for p in params:
                self.dist.broadcast(p.data, 0)

    def average_gradients(self, params: list) -> None:
        """Replace each gradient by its mean over ranks (a missing gradient counts as zero)."""
        import torch

        if self.world == 1:
            return
        for p in params:
            if p.grad is None:
                p.grad = torch.zeros_like(p)
        flat = torch.cat([p.grad.reshape(-1) for p in params])
        self.dist.all_reduce(flat)
        flat /= self.world
        i = 0
        for p in params:
            p.grad.copy_(flat[i : i + p.numel()].view_as(p))
            i += p.numel()

    def barrier(self) -> None:
        if self.world > 1:
            self.dist.barrier()

    def spread(self, params: list) -> float:
        """The largest difference of a parameter between ranks (0.0: all ranks hold the same weights)."""
        import torch

        if self.world == 1:
            return 0.0
        flat = torch.cat([p.detach().reshape(-1) for p in params])
        hi, lo = flat.clone(), flat.clone()
        self.dist.all_reduce(hi, op=self.dist.ReduceOp.MAX)
        self.dist.all_reduce(lo, op=self.dist.ReduceOp.MIN)
        return float((hi - lo).abs().max())

    def gather(self, value: float) -> list[float]:
        """``value`` of every rank, in rank order."""
        import torch

        if self.world == 1:
            return [value]
        out = [torch.zeros(1, dtype=torch.float64, device=self.device) for _ in range(self.world)]
        self.dist.all_gather(out, torch.tensor([value], dtype=torch.float64, device=self.device))
        return [float(x) for x in out]

    def close(self) -> None:
        if self.world > 1 and self.dist.is_initialized():
            self.dist.destroy_process_group()


def _frozen(module):
    module.eval()
    for p in module.parameters():
        p.requires_grad_(False)
    return module


class Agent:
    """The BG-CMA agent: frozen predictor and depth encoder, trainable RGB encoder and policy."""

    def __init__(self, cfg: TrainConfig, predictor):
        import torch

        from tinav.agent.models import RGBEncoder
        from tinav.agent.policy import WaypointCMA

        self.cfg = cfg
        self.device = torch.device(cfg.device)
        self.predictor = _frozen(predictor).to(self.device)
        self.rgb = RGBEncoder(256).to(self.device)
        self.policy = WaypointCMA(ablate_instruction=cfg.ablate_instruction, ablate_rgb=cfg.ablate_rgb, ablate_depth=cfg.ablate_depth)
        self.policy.to(self.device)
        self.params = list(self.rgb.parameters()) + list(self.policy.parameters())
        self.torch = torch

    def state_dict(self) -> dict:
        return {"rgb": self.rgb.state_dict(), "policy": self.policy.state_dict(), "predictor": self.predictor.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        self.rgb.load_state_dict(d["rgb"])
        self.policy.load_state_dict(d["policy"])
        self.predictor.load_state_dict(d["predictor"])

    def _inputs(self, obs, cands, text, text_mask):
        """The policy's first inputs: ``C``, its mask, the fused candidates ``V`` and their mask."""
        torch, dev = self.torch, self.device
        n, k = cands.mask.shape
        idx = torch.from_numpy(cands.view)
        rgb_views = torch.from_numpy(obs["rgb"])[torch.arange(n)[:, None], idx].to(dev)  # (N, K, H, W, 3)
        depth_views = torch.from_numpy(obs["depth"])[torch.arange(n)[:, None], idx].float().to(dev)
        rgb_f = self.rgb(rgb_views.reshape(n * k, *rgb_views.shape[2:])).reshape(n, k, -1)
        with torch.no_grad():
            depth_f = self.predictor.depth(depth_views.reshape(n * k, *depth_views.shape[2:])).reshape(n, k, -1)
        v = self.policy.candidates(rgb_f, depth_f, torch.from_numpy(cands.heading).float().to(dev))
        c = self.policy.text(text.to(dev), text_mask.to(dev))
        return c, text_mask.to(dev), v, torch.from_numpy(cands.mask).to(dev)

    def step(self, obs, cands, text, text_mask, prev_heading, h, not_done):
        """Logits ``(N, K + 1)`` and the new state for one decision of N agents."""
        dev = self.device
        logits, h, attn = self.policy(*self._inputs(obs, cands, text, text_mask), prev_heading.to(dev), h.to(dev), not_done.to(dev))
        return logits.cpu(), h, attn


class _WithERG:
    """The detector and the ERG (trainable GCN, frozen label embeddings) of the ``+erg`` agents."""

    def _init_erg(self, cfg: TrainConfig, labels: np.ndarray | None) -> None:
        from tinav.agent.detect import Detector, DetectorConfig
        from tinav.agent.erg import ERG

        if labels is None and cfg.label_embedding:
            from tinav.agent.erg import label_embeddings
            from tinav.agent.text import MiniLM

            labels = label_embeddings(MiniLM())
        self.erg = ERG(labels if cfg.label_embedding else None).to(self.device)
        self.detector = Detector(DetectorConfig(kind=cfg.detector, seed=cfg.seed))
        self._categories: dict[str, dict[int, int]] = {}  # by scene id (eval envs load their own scene objects)

    def _nodes(self, core, rows: np.ndarray, views) -> np.ndarray:
        """Node matrices ``(N, U, D)``; ``views(i)`` gives row ``i``'s ``(semantic, depth in metres, headings)``."""
        from tinav.agent.detect import scene_categories
        from tinav.agent.erg import erg_nodes

        out = []
        for i, r in enumerate(rows):
            scene = core.scene[r]
            cats = self._categories.get(scene.scene_id)
            if cats is None:
                cats = self._categories[scene.scene_id] = scene_categories(scene)
            sem, depth, headings = views(i)
            out.append(erg_nodes(self.detector.detect(sem, depth, headings, cats, (core.episode[r].episode_id, core.steps[r]))))
        return np.stack(out)


class LowLevelAgent(_WithERG):
    """The low-level CMA agent: the predictor's frozen depth CNN, a trainable RGB CNN and the policy (and the ERG for ``+erg``)."""

    def __init__(self, cfg: TrainConfig, predictor, labels: np.ndarray | None = None):
        import torch

        from tinav.agent.cma import CMAPolicy
        from tinav.agent.models import RGBEncoder

        self.cfg = cfg
        self.device = torch.device(cfg.device)
        self.predictor = _frozen(predictor).to(self.device)
        self.rgb = RGBEncoder(256).to(self.device)
        self.with_erg = cfg.model in WITH_ERG
        if self.with_erg:
            self._init_erg(cfg, labels)
        self.policy = CMAPolicy(
            ablate_instruction=cfg.ablate_instruction,
            ablate_rgb=cfg.ablate_rgb,
            ablate_depth=cfg.ablate_depth,
            object_dim=self.erg.out_dim if self.with_erg else None,
        )
        self.policy.to(self.device)
        self.params = list(self.rgb.parameters()) + list(self.policy.parameters()) + (list(self.erg.parameters()) if self.with_erg else [])
        self.torch = torch

    def state_dict(self) -> dict:
        d = Agent.state_dict(self)
        return {**d, "erg": self.erg.state_dict()} if self.with_erg else d

    def load_state_dict(self, d: dict) -> None:
        Agent.load_state_dict(self, d)
        if self.with_erg:
            self.erg.load_state_dict(d["erg"])

    def nodes(self, core, rows: np.ndarray, obs) -> np.ndarray:
        """The ERG nodes of each row's current view (heading 0)."""
        scale = core.cfg.max_depth if core.cfg.normalize_depth else 1.0
        return self._nodes(core, rows, lambda i: (obs["semantic"][i][None], obs["depth"][i, ..., 0][None] * scale, np.zeros(1)))

    def encode(self, text, text_mask):
        """Instruction features ``C`` ``(N, M, 256)``: encode once per episode, reuse every step."""
        return self.policy.text(text.to(self.device), text_mask.to(self.device))

    def step(self, obs, c, text_mask, prev_action, state, not_done, nodes=None):
        """Logits ``(N, 4)``, the new state and the attention weights for one step of N agents.

        ``c`` is :meth:`encode`'s output for the rows' instructions; ``nodes`` (``+erg``) :meth:`nodes`'.
        """
        from tinav.agent.cma import spatial

        torch, dev = self.torch, self.device
        rgb = torch.from_numpy(obs["rgb"]).to(dev).permute(0, 3, 1, 2).float() / 255.0 - 0.5
        depth = torch.from_numpy(obs["depth"]).to(dev).permute(0, 3, 1, 2).float()
        r = spatial(self.rgb.net, rgb)
        with torch.no_grad():
            d = spatial(self.predictor.depth.net, depth)
        erg = self.erg(torch.from_numpy(nodes).to(dev)) if self.with_erg else None
        objects = erg["O"] if erg is not None else None
        logits, state, attn = self.policy(c, text_mask.to(dev), r, d, prev_action.to(dev), state.to(dev), not_done.to(dev), objects)
        if erg is not None:
            attn["erg"] = erg
        return logits.cpu(), state, attn


class GraphAgent(Agent, _WithERG):
    """Graph-CMA: BG-CMA's agent plus the detector and the ERG (trainable GCN, frozen label embeddings)."""

    def __init__(self, cfg: TrainConfig, predictor, labels: np.ndarray | None = None):
        from tinav.agent.models import RGBEncoder
        from tinav.agent.policy import GraphCMA

        super().__init__(cfg, predictor)
        self._init_erg(cfg, labels)
        self.rgb = RGBEncoder(256).to(self.device)
        self.policy = GraphCMA(
            object_dim=self.erg.out_dim, ablate_instruction=cfg.ablate_instruction, ablate_rgb=cfg.ablate_rgb, ablate_depth=cfg.ablate_depth
        ).to(self.device)
        self.params = list(self.rgb.parameters()) + list(self.policy.parameters()) + list(self.erg.parameters())

    def state_dict(self) -> dict:
        return {**super().state_dict(), "erg": self.erg.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        super().load_state_dict(d)
        self.erg.load_state_dict(d["erg"])

    def nodes(self, core, rows: np.ndarray, obs, cands) -> np.ndarray:
        """Algorithm 1's node matrices ``(N, U, D)`` from the detections in each row's candidate views."""
        scale = core.cfg.max_depth if core.cfg.normalize_depth else 1.0

        def views(i):
            valid = np.flatnonzero(cands.mask[i])
            v = cands.view[i, valid]
            return obs["semantic"][i, v], obs["depth"][i, v, ..., 0] * scale, cands.heading[i, valid]

        return self._nodes(core, rows, views)

    def step(self, obs, cands, text, text_mask, prev_heading, h, not_done, nodes=None):
        """As :meth:`Agent.step` with the ERG; the attention weights add ``"erg"`` (``O``, ``Z``, ``H``)."""
        torch, dev = self.torch, self.device
        self._erg = self.erg(torch.from_numpy(nodes).to(dev))
        inputs = self._inputs(obs, cands, text, text_mask)
        logits, h, attn = self.policy(*inputs, prev_heading.to(dev), h.to(dev), not_done.to(dev), self._erg["O"])
        return logits.cpu(), h, {**attn, "erg": self._erg}


def make_agent(cfg: TrainConfig, predictor):
    """The agent of ``cfg.model``."""
    if cfg.model == "graph-cma":
        return GraphAgent(cfg, predictor)
    return LowLevelAgent(cfg, predictor) if cfg.model in LOW_LEVEL else Agent(cfg, predictor)


def _make_env(cfg: TrainConfig, split: str, n: int):
    import gymnasium as gym

    import tinav.envs  # noqa: F401

    env_id = "tinav/VLNCE-v0" if cfg.model in LOW_LEVEL else "tinav/VLNCE-Waypoint-v0"
    return gym.make_vec(
        env_id,
        num_envs=n,
        vectorization_mode="vector_entry_point",
        data=cfg.data,
        split=split,
        width=cfg.view_size,
        height=cfg.view_size,
        threads=cfg.threads,
        semantic=cfg.model in WITH_ERG,
    )


def _load_predictor(cfg: TrainConfig, dist: Dist | None = None):
    import torch

    from tinav.agent.models import WaypointPredictor
    from tinav.agent.pretrain import PretrainConfig, pretrain

    path = cfg.predictor
    if path is None:
        path = cfg.out / "predictor" / "waypoint_predictor.pt"
        if not path.exists() and (dist is None or dist.main):
            quick, demo = cfg.preset == "quick", cfg.preset == "demo"
            pretrain(
                PretrainConfig(
                    data=cfg.data,
                    out=path.parent,
                    poses_per_house=4 if quick else 40,
                    eval_poses_per_house=2 if quick else 20,
                    view_size=cfg.view_size,
                    epochs=1 if quick else 4 if demo else 8,
                    seed=cfg.seed,
                    threads=cfg.threads,
                ),
                progress=not quick,
            )
        if dist is not None:
            dist.barrier()  # the other ranks wait for rank 0's predictor
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        model = WaypointPredictor()
        model.load_state_dict(state["model"])
    except Exception as e:  # torch.load raises many kinds on a bad file: all mean the same here
        raise SystemExit(f"{path}: not a waypoint predictor checkpoint ({type(e).__name__}: {str(e).splitlines()[0]})") from None
    return model


# ---------------------------------------------------------------------------------------------
# The algorithm
# ---------------------------------------------------------------------------------------------
def _epoch_seeds(cfg: TrainConfig, epoch: int, n: int, rank: int) -> list[int]:
    # One independent seed per row, epoch and rank: consecutive integers would let row i of
    # epoch e+1 replay row i+1 of epoch e.
    key = [cfg.seed, epoch] + ([rank] if rank else [])
    return [int(x) for x in np.random.SeedSequence(key).generate_state(n)]


class _Updater:
    """Accumulates the loss of ``chunk`` steps, then backpropagates, averages over ranks and steps."""

    def __init__(self, cfg: TrainConfig, agent, opt, dist: Dist, epoch: int):
        self.cfg, self.agent, self.opt, self.dist, self.epoch = cfg, agent, opt, dist, epoch
        self.loss, self.steps, self.losses = 0.0, 0, []
        self.bad: tuple[int, float] | None = None

    def _stop(self):
        where = f"at epoch {self.epoch + 1}, step {self.bad[0]}" if self.bad else "on another rank"
        value = f"{self.bad[1]}" if self.bad else "non-finite"
        raise SystemExit(f"training: loss became {value} {where}; lower --lr or check the data")

    def add(self, loss, t: int) -> bool:
        """Add step ``t``'s loss; True when an update was made (detach the recurrent state then)."""
        import torch

        if not torch.isfinite(loss) and self.bad is None:
            self.bad = (t, loss.item())
            if self.dist.world == 1:
                self._stop()
        if self.bad is None:
            self.loss = self.loss + loss
            self.steps += 1
        if (t + 1) % self.cfg.chunk and t + 1 != self.cfg.sizes.steps_per_epoch:
            return False
        if self.dist.world > 1:  # every rank stops together (one rank alone would leave the others in all_reduce)
            flag = torch.tensor([0.0 if self.bad is None else 1.0], device=self.dist.device)
            self.dist.dist.all_reduce(flag, op=self.dist.dist.ReduceOp.MAX)
            if flag.item() > 0:
                self._stop()
        if self.steps == 0:
            return False
        self.opt.zero_grad()
        (self.loss / self.steps).backward()
        self.dist.average_gradients(self.agent.params)
        torch.nn.utils.clip_grad_norm_(self.agent.params, 5.0)
        self.opt.step()
        self.losses.append(float(self.loss.item()))
        self.loss, self.steps = 0.0, 0
        return True

    def mean(self) -> float:
        return float(np.sum(self.losses) / self.cfg.sizes.steps_per_epoch)


def run_epoch(cfg: TrainConfig, agent, opt, env, text_feats, epoch: int, dist: Dist | None = None) -> dict:
    """One epoch of imitation; returns the mean loss, the oracle agreement and β."""
    dist = dist or Dist(cfg.device)
    if cfg.model not in LOW_LEVEL:
        return _run_epoch_waypoints(cfg, agent, opt, env, text_feats, epoch, dist)
    return _run_epoch_low_level(cfg, agent, opt, env, text_feats, epoch, dist)


class _GraphLoss:
    """λ·L_G between each row's ERG now and at its previous step, over the rows still in the same episode."""

    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg
        self.last_nodes = self.last_hidden = None
        self.values: list[float] = []

    def step(self, nodes: np.ndarray, hidden, same_episode: np.ndarray, rng):
        """The weighted loss of this step (0.0 without pairs); remembers this step for the next."""
        import torch

        from tinav.agent.erg import detected_pairs, edge_features, info_nce

        terms = []
        if self.last_nodes is not None and self.cfg.lambda_g > 0:
            for i in np.flatnonzero(same_episode):
                pairs = torch.from_numpy(detected_pairs(self.last_nodes[i], nodes[i], rng=rng))
                if len(pairs) >= 2:
                    terms.append(info_nce(edge_features(self.last_hidden[i], pairs), edge_features(hidden[i], pairs), self.cfg.tau))
        self.last_nodes, self.last_hidden = nodes, hidden
        if not terms:
            return 0.0
        l_g = torch.stack(terms).mean()
        self.values.append(float(l_g.item()))
        return self.cfg.lambda_g * l_g

    def detach(self) -> None:
        """After an update the graph is freed: keep the previous step's states as constants."""
        if self.last_hidden is not None:
            self.last_hidden = self.last_hidden.detach()

    def mean(self) -> float | None:
        return float(np.mean(self.values)) if self.values else None


def _run_epoch_waypoints(cfg: TrainConfig, agent: Agent, opt, env, text_feats, epoch: int, dist: Dist) -> dict:
    import torch
    from tqdm import tqdm

    from tinav.agent.bgcma import oracle, propose, schedule_beta, to_env_actions

    torch.manual_seed(cfg.seed * 1000 + epoch + 7919 * dist.rank)
    rng = np.random.default_rng([cfg.seed, epoch] + ([dist.rank] if dist.rank else []))
    n = env.num_envs
    core = env.unwrapped.core if hasattr(env, "unwrapped") else env.core
    obs, info = env.reset(seed=_epoch_seeds(cfg, epoch, n, dist.rank))
    h = torch.zeros(n, agent.policy.hidden, device=agent.device)
    prev = torch.zeros(n)
    # Autoreset is NEXT_STEP: the step after an episode ends only resets it (its action is
    # ignored, so it carries no loss), and the step after that starts the new episode.
    pending = np.zeros(n, dtype=bool)
    fresh = np.ones(n, dtype=bool)
    beta = schedule_beta(epoch)
    agree = []
    upd = _Updater(cfg, agent, opt, dist, epoch)
    rows = np.arange(n)
    quiet = cfg.preset == "quick" or not dist.main
    graph = cfg.model == "graph-cma"
    lg = _GraphLoss(cfg)
    for t in tqdm(range(cfg.sizes.steps_per_epoch), desc=f"epoch {epoch + 1}/{cfg.sizes.epochs}", leave=False, disable=quiet):
        cands = propose(agent.predictor, obs["depth"], cfg.max_candidates)
        text, tmask = _batch_text(text_feats, info["episode_id"])
        prev = torch.where(torch.from_numpy(fresh), torch.zeros(n), prev)
        if graph:
            nodes = agent.nodes(core, rows, obs, cands)
            logits, h, attn = agent.step(obs, cands, text, tmask, prev, h, torch.from_numpy(~fresh).float(), nodes)
        else:
            logits, h, _ = agent.step(obs, cands, text, tmask, prev, h, torch.from_numpy(~fresh).float())
        target = oracle(core, rows, cands)
        valid = torch.from_numpy(~pending).float()
        per_row = torch.nn.functional.cross_entropy(logits, torch.from_numpy(target), reduction="none")
        loss = (per_row * valid).sum() / valid.sum().clamp(min=1.0)
        if graph:
            loss = loss + lg.step(nodes, attn["erg"]["H"], ~fresh & ~pending, rng)
        greedy = logits.argmax(-1).numpy()
        agree.append(float(np.mean((greedy == target)[~pending])) if (~pending).any() else np.nan)
        act = np.where(rng.random(n) < beta, target, greedy)
        obs, _, term, trunc, info = env.step(to_env_actions(cands, act))
        k = cands.mask.shape[1]
        prev = torch.from_numpy(np.where(act >= k, 0.0, cands.heading[rows, np.minimum(act, k - 1)])).float()
        fresh, pending = pending, term | trunc
        if upd.add(loss, t):
            h = h.detach()
            lg.detach()
    out = {"loss": upd.mean(), "oracle_agreement": float(np.nanmean(agree)), "beta": beta}
    if graph:
        out["loss_g"] = lg.mean()
    return out


def _run_epoch_low_level(cfg: TrainConfig, agent: LowLevelAgent, opt, env, text_feats, epoch: int, dist: Dist) -> dict:
    import torch
    from tqdm import tqdm

    from tinav.agent.cma import FollowerOracle, dagger_beta, inflection_weights

    torch.manual_seed(cfg.seed * 1000 + epoch + 7919 * dist.rank)
    rng = np.random.default_rng([cfg.seed, epoch] + ([dist.rank] if dist.rank else []))
    n = env.num_envs
    core = env.unwrapped.core if hasattr(env, "unwrapped") else env.core
    obs, info = env.reset(seed=_epoch_seeds(cfg, epoch, n, dist.rank))
    state = agent.policy.initial_state(n).to(agent.device)
    prev = torch.zeros(n, dtype=torch.long)
    pending = np.zeros(n, dtype=bool)
    fresh = np.ones(n, dtype=bool)
    prev_oracle = np.full(n, -1)
    follow = FollowerOracle(along_path=cfg.model.startswith("law"))
    beta = dagger_beta(epoch)
    graph = agent.with_erg
    lg = _GraphLoss(cfg)
    agree = []
    upd = _Updater(cfg, agent, opt, dist, epoch)
    rows = np.arange(n)
    quiet = cfg.preset == "quick" or not dist.main
    c = ids = None
    for t in tqdm(range(cfg.sizes.steps_per_epoch), desc=f"epoch {epoch + 1}/{cfg.sizes.epochs}", leave=False, disable=quiet):
        # The instruction is encoded when a row's episode changes or the last update freed the
        # graph, not at every step (VLN-CE encodes it once per rollout).
        if c is None or not np.array_equal(ids, info["episode_id"]):
            ids = np.array(info["episode_id"])
            text, tmask = _batch_text(text_feats, ids)
            c = agent.encode(text, tmask)
        prev = torch.where(torch.from_numpy(fresh), torch.zeros_like(prev), prev)
        prev_oracle = np.where(fresh, -1, prev_oracle)
        nodes = agent.nodes(core, rows, obs) if graph else None
        logits, state, attn = agent.step(obs, c, tmask, prev, state, torch.from_numpy(~fresh).float(), nodes)
        target = follow(core, rows, fresh)
        w = inflection_weights(target, prev_oracle) * ~pending
        per_row = torch.nn.functional.cross_entropy(logits, torch.from_numpy(target), reduction="none")
        wt = torch.from_numpy(w).float()
        loss = (per_row * wt).sum() / wt.sum().clamp(min=1.0)
        if graph:
            loss = loss + lg.step(nodes, attn["erg"]["H"], ~fresh & ~pending, rng)
        greedy = logits.argmax(-1).numpy()
        agree.append(float(np.mean((greedy == target)[~pending])) if (~pending).any() else np.nan)
        act = np.where(rng.random(n) < beta, target, greedy)
        prev_oracle = target
        obs, _, term, trunc, info = env.step(act)
        prev = torch.from_numpy(act + 1)
        fresh, pending = pending, term | trunc
        if upd.add(loss, t):
            state, c = state.detach(), None
            lg.detach()
    out = {"loss": upd.mean(), "oracle_agreement": float(np.nanmean(agree)), "beta": beta}
    if graph:
        out["loss_g"] = lg.mean()
    return out


def evaluate(cfg: TrainConfig, agent, split: str, episodes: int, text_feats, num_envs: int = 8) -> dict:
    """Greedy rollouts of the first ``episodes`` of ``split`` (batched); the aggregated VLN-CE metrics."""
    from tinav.agent.actors import LowLevelPolicyActor, WaypointPolicyActor, rollout
    from tinav.metrics import aggregate

    env = _make_env(cfg, split, min(num_envs, episodes))
    ids = [e.episode_id for e in env.core.source.episodes[:episodes]]
    actor = LowLevelPolicyActor(agent, text_feats) if cfg.model in LOW_LEVEL else WaypointPolicyActor(agent, text_feats, cfg.max_candidates)
    return aggregate(rollout(env, ids, actor, progress=cfg.preset != "quick", desc=f"eval {split}"))


def train(cfg: TrainConfig) -> dict:
    """Run (or resume) training; return the last log row."""
    import torch

    from tinav.agent.text import MiniLM
    from tinav.data import load_split
    from tinav.runtime import init_taichi

    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch sees no CUDA device here")
    dist = Dist(cfg.device)
    threads = init_taichi(cfg.threads)
    torch.set_num_threads(threads)
    cfg.out.mkdir(parents=True, exist_ok=True)
    # --- data and models --------------------------------------------------------------------
    predictor = _load_predictor(cfg, dist)
    minilm = MiniLM()
    train_eps, _ = load_split(cfg.data / "train" / "train.json.gz")
    val_eps, _ = load_split(cfg.data / "val_unseen" / "val_unseen.json.gz")
    # Episode ids restart in every split: keep one feature table per split.
    train_feats = _text_features(minilm, train_eps, progress=dist.main)
    val_feats = _text_features(minilm, val_eps[: cfg.sizes.eval_episodes], progress=dist.main)
    torch.manual_seed(cfg.seed)
    agent = make_agent(cfg, predictor)
    if cfg.rgb_init is not None:
        try:
            agent.rgb.load_state_dict(torch.load(cfg.rgb_init, map_location=cfg.device, weights_only=True)["model"])
        except Exception as e:
            raise SystemExit(f"{cfg.rgb_init}: not an RGB encoder checkpoint ({type(e).__name__})") from None
    dist.broadcast(agent.params)
    opt = torch.optim.Adam(agent.params, lr=cfg.lr)
    start, best = 0, -1.0
    last = cfg.out / "last.pt"
    log_path = cfg.out / "log.jsonl"
    if cfg.resume:
        if not last.exists():
            raise SystemExit(f"--resume: {last} does not exist")
        try:
            ck = torch.load(last, map_location=cfg.device, weights_only=False)
            mine = _config_dict(cfg)
            for key in RESUME_KEYS:
                if key in ck["config"] and ck["config"][key] != mine[key]:
                    raise ValueError(f"field 'config.{key}' is {ck['config'][key]!r}, this run has {mine[key]!r}")
            agent.load_state_dict(ck["agent"])
            opt.load_state_dict(ck["optimizer"])
            start, best = ck["epoch"], ck["best_spl"]
        except Exception as e:
            raise SystemExit(
                f"{last}: cannot resume from this checkpoint ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
            ) from None
        # Log rows of an epoch whose checkpoint was never written are dropped (it is rerun).
        if log_path.exists() and dist.main:
            from tinav.readme import atomic_write

            kept = [line for line in log_path.read_text().splitlines() if line.strip() and json.loads(line)["epoch"] <= start]
            atomic_write(log_path, "".join(f"{line}\n" for line in kept))
    env = _make_env(cfg, "train", cfg.sizes.num_envs)
    row: dict = {}
    # --- epochs -------------------------------------------------------------------------------
    for epoch in range(start, cfg.sizes.epochs):
        t0 = time.time()
        stats = run_epoch(cfg, agent, opt, env, train_feats, epoch, dist)
        if dist.world > 1:
            # Each rank learns from its own episodes; the averaged updates keep the weights equal.
            stats["rank_losses"] = dist.gather(stats["loss"])
            stats["rank_weight_spread"] = dist.spread(agent.params)
            stats["world_size"] = dist.world
        if dist.main:
            val = evaluate(cfg, agent, "val_unseen", cfg.sizes.eval_episodes, val_feats)
            row = {"epoch": epoch + 1, **stats, **{f"val_unseen_{k}": v for k, v in val.items()}, "seconds": round(time.time() - t0, 1)}
            row = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}
            with log_path.open("a") as f:
                f.write(json.dumps(row) + "\n")
            ck = {
                "agent": agent.state_dict(),
                "optimizer": opt.state_dict(),
                "epoch": epoch + 1,
                "best_spl": best,
                "config": _config_dict(cfg),
                "world_size": dist.world,
            }
            if val.get("spl", -1.0) > best:
                best = ck["best_spl"] = val["spl"]
                _atomic_torch_save(ck, cfg.out / "best.pt")
            _atomic_torch_save(ck, last)
            _plot(log_path, cfg.out / "curve.png")
        dist.barrier()
    dist.close()
    return row


def _config_dict(cfg: TrainConfig) -> dict:
    d = asdict(cfg)
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in d.items()}


def _plot(log_path: Path, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
    fig, ax = plt.subplots(1, 2, figsize=(8, 3))
    ep = [r["epoch"] for r in rows]
    ax[0].plot(ep, [r["loss"] for r in rows], marker="o")
    ax[0].set_xlabel("epoch")
    ax[0].set_ylabel("imitation loss")
    ax[1].plot(ep, [r.get("val_unseen_success") or 0.0 for r in rows], marker="o", label="SR")
    ax[1].plot(ep, [r.get("val_unseen_spl") or 0.0 for r in rows], marker="o", label="SPL")
    ax[1].set_xlabel("epoch")
    ax[1].legend()
    fig.tight_layout()
    tmp = out.with_name(f".{out.stem}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(out)


if __name__ == "__main__":
    last_row = train(tyro.cli(TrainConfig))
    if last_row:  # rank 0 (the other ranks of a torchrun job return nothing)
        print(json.dumps(last_row))
