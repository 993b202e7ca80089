"""Training by imitation: ``python -m tinav.train --model MODEL --data DATA --out RUN``.

Every model (``tinav.agent.registry``) trains through the one loop of :func:`run_epoch`: the N
rows of one vector env decide together (the agent's own decision step,
``tinav.agent.agents``), the oracle labels each decision, and the executed action is the oracle's
with probability β, else the policy's. Every ``chunk`` steps the loss of those steps is
backpropagated through them (truncated BPTT).

- Waypoint models (``bg-cma``, ``graph-cma``) act in ``tinav/VLNCE-Waypoint-v0``. The waypoint
  predictor is pretrained first (``tinav.agent.pretrain``, unless ``--predictor`` names one); the
  oracle is BG-CMA's (STOP within 1.5 m, else the candidate geodesically closest to the goal),
  with schedule sampling ``β = 0.75^(epoch // 5 + 1)``.
- Low-level models (``cma``, ``law`` and their ``+erg``) act in ``tinav/VLNCE-v0``: the
  shortest-path follower (to the goal, or along the reference path for LAW) as oracle,
  inflection-weighted cross-entropy and DAgger with ``β = 0.75^epoch``.
- The +ERG models add λ·L_G (``tinav.agent.erg.GraphLoss``) to the imitation loss.

The visual encoders are frozen, as BG-CMA freezes its ResNets: depth is the predictor's CNN, and
RGB a small CNN pretrained on simulator labels (``tinav.agent.pretrain_rgb``, unless
``--rgb-encoder`` names one), since no ImageNet ResNet can be had offline. ``--finetune-rgb`` trains
the RGB CNN with the policy instead (the ablation; from scratch, or from ``--rgb-encoder``).

The optimizer is the model's: AdamW for the waypoint models (BG-CMA's recipe) at lr 1e-3 (BG-CMA's 1e-4 with
the 20 times fewer updates that fit here did not learn to read the instruction; see ``tinav.agent.registry``),
Adam with lr 2.5e-4 for the low-level ones (VLN-CE's).

Determinism and resume: every epoch re-seeds its environments and its sampling from
``(seed, epoch, rank)``, and a checkpoint is written atomically after each epoch with the model,
the optimizer and the epoch, so ``--resume`` continues exactly where the last epoch ended.

Scale-out: under ``torchrun --nproc_per_node N`` each rank owns its own vector env and seeds
(``tinav.distributed``); rank 0 evaluates, logs and writes checkpoints.
"""

from __future__ import annotations

import json
import math
import shlex
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
from tqdm import tqdm

from tinav import cli, timing
from tinav.agent.actors import PolicyActor, rollout
from tinav.agent.agents import AgentConfig, text_features
from tinav.agent.checkpoint import load_predictor, read_checkpoint, save_checkpoint
from tinav.agent.erg import ERGDesign, GraphLoss
from tinav.agent.pretrain import PretrainConfig, pretrain
from tinav.agent.pretrain_rgb import RGBPretrainConfig, pretrain_rgb
from tinav.agent.registry import ERG_DESIGN_MODELS, ModelName, Preset, StorePreset, model_spec
from tinav.agent.semmap import MAP_CELLS
from tinav.agent.store import FeatureStore, StoreData, StoreReplay, collect
from tinav.agent.text import MiniLM
from tinav.data import SceneStore, check_episodes, read_split, split_path
from tinav.distributed import Dist
from tinav.errors import InputError
from tinav.io import append_line, atomic_write, sha256_file, strict_json, torch_load
from tinav.metrics import aggregate
from tinav.runtime import init_taichi
from tinav.scene.categories import NUM_CATEGORIES
from tinav.viz.plots import learning_curve


@dataclass
class TrainConfig:
    """Imitation learning of a VLN-CE agent in tinav.

    ``--config FILE`` (a run folder's ``config.yaml``) sets every option; flags given beside it override them.
    """

    data: Path
    """Dataset folder (``python -m tinav.data generate``)."""
    out: Path
    """Run folder: checkpoints, ``log.jsonl``, ``curve.png``, ``config.yaml``, ``tensorboard/``."""
    model: ModelName = "bg-cma"
    """Which agent: VLN-CE's low-level CMA, LAW (CMA with a reference-path oracle), either with the ERG,
    BG-CMA over predicted waypoints, or Graph-CMA (BG-CMA with the ERG)."""
    preset: Literal["default", "demo", "quick"] = "default"
    """Run size (``demo``: a few minutes, for ``make demo``; ``quick``: a smoke run of seconds)."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of everything."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device."""
    view_size: Annotated[int, cli.at_least(16, 512)] = 64
    """Panorama view size in pixels (16 to 512)."""
    max_candidates: Annotated[int, cli.at_least(1)] = 5
    """Candidate waypoints kept by NMS (the Graph-CMA paper: 6)."""
    lr: Annotated[float | None, cli.above(0.0)] = None
    """Learning rate; default: the model's (1e-3 with AdamW for the waypoint models, BG-CMA's optimizer; 2.5e-4 with
    Adam for the low-level ones, VLN-CE's)."""
    lr_schedule: Literal["constant", "cosine"] | None = None
    """Learning rate over the run: constant, or a cosine from ``--lr`` down to a tenth of it at the last update (set
    before each update from the epoch and the step, so ``--resume`` continues it exactly); default: the model's
    (cosine for the waypoint models, constant for the low-level ones)."""
    chunk: Annotated[int | None, cli.at_least(1)] = None
    """Steps per update (truncated backpropagation through time); default: the model's (10 waypoint, 25 low-level)."""
    predictor: Path | None = None
    """Pretrained waypoint predictor (``python -m tinav.agent.pretrain``); None: pretrain it first."""
    rgb_encoder: Path | None = None
    """Pretrained RGB encoder (``python -m tinav.agent.pretrain_rgb``), frozen; None: pretrain one into the run folder
    first (with ``--finetune-rgb``, None trains the RGB CNN from scratch)."""
    finetune_rgb: bool = False
    """Train the RGB CNN with the policy (the ablation of the frozen, pretrained encoder)."""
    ablate_instruction: bool = False
    """Train without the instruction."""
    ablate_rgb: bool = False
    """Train without RGB."""
    ablate_depth: bool = False
    """Train without depth features in the policy."""
    detector: Literal["semantic", "oracle"] = "semantic"
    """Graph-CMA's detector: the noisy one built from the semantic sensor, or the noiseless oracle."""
    lambda_g: Annotated[float, cli.at_least(0.0)] = 1.0
    """Weight of Graph-CMA's consistency loss L_G (0: without L_G)."""
    tau: Annotated[float, cli.above(0.0)] = 0.1
    """Temperature of L_G."""
    label_embedding: bool = True
    """Graph-CMA's ``O = ReLU(Z · D_lab)`` with MiniLM label embeddings (False: one-hot ``D_lab``)."""
    erg_anchor: bool | None = None
    """Graph-CMA's ERG: ``Z ← Z + diag(q)``, each row of ``O`` anchored on its category's label (default: on)."""
    erg_labels: Literal["sentence", "centred"] | None = None
    """Graph-CMA's label embeddings ``D_lab``: MiniLM's, or the same less their mean row (default: centred)."""
    erg_mask: bool | None = None
    """Graph-CMA's object attentions over the detected categories only (default: on)."""
    erg_lg_on: Literal["hidden", "objects"] | None = None
    """What L_G's edge features are made of: the GCN's last hidden layer, or ``O`` (default: objects)."""
    erg_scale: Literal["scaled", "paper"] | None = None
    """Graph-CMA's object attention scores: unscaled as in the paper, or divided by √d (default: paper).
    The ``erg_*`` options are graph-cma's and graph-cma+'s (tinav.agent.erg.ERGDesign); ``legacy`` runs set
    --erg-anchor False --erg-labels sentence --erg-mask False --erg-lg-on hidden --erg-scale scaled."""
    loop: Literal["store", "online"] | None = None
    """How the model trains: over a feature store (``store``: the low-level models' default, VLN-CE's recipe: frames
    collected once with the frozen encoders, trained over for many epochs, teacher forcing then DAgger), or ``online``
    (every step rendered and encoded during training; the waypoint models' only loop)."""
    store: Path | None = None
    """The feature store (default: ``out/store``). A store another run collected is reused when its encoders, oracle,
    views and detector match (a one-line error names the field that does not)."""
    store_dtype: Literal["float16", "float32"] = "float16"
    """Precision of the store's RGB, depth and ERG features (float16 halves the store; the labels are exact)."""
    resume: bool = False
    """Continue from ``out/last.pt``."""
    epochs: Annotated[int | None, cli.at_least(1)] = None
    """Override the preset's number of epochs."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi and torch threads (default: every core)."""
    tensorboard: bool = True
    """Mirror the log's scalars to TensorBoard event files in ``out/tensorboard`` (with the ``tensorboard`` extra;
    without it, one note and no events)."""
    sizes: Preset = field(init=False)
    store_sizes: StorePreset | None = field(init=False)

    def __post_init__(self) -> None:
        """Derive the run sizes and the update length from the model and the preset."""
        spec = model_spec(self.model)
        self.sizes = spec.presets[self.preset]
        if self.loop is None:
            self.loop = "store" if spec.store_presets else "online"
        self.store_sizes = spec.store_presets[self.preset] if spec.store_presets and self.loop == "store" else None
        if self.store_sizes is not None:
            # The shared parts (the envs, the evaluation, the epochs) read the store's sizes.
            st = self.store_sizes
            self.sizes = Preset(
                epochs=st.epochs, steps_per_epoch=0, num_envs=st.num_envs, eval_episodes=st.eval_episodes, eval_max_steps=st.eval_max_steps
            )
        if self.chunk is None:
            self.chunk = spec.chunk
        if self.lr is None:
            self.lr = spec.lr
        if self.lr_schedule is None:
            self.lr_schedule = spec.lr_schedule
        if self.epochs is not None:
            self.sizes = replace(self.sizes, epochs=self.epochs)
        # The ERG's design: graph-cma's defaults are ERGDesign's; the other models' ERG (if any) is the legacy one.
        fixed = self.model in ERG_DESIGN_MODELS
        design = ERGDesign() if fixed else ERGDesign.legacy()
        for key, value in design.as_dict().items():
            name = f"erg_{key}"
            if getattr(self, name) is None:
                setattr(self, name, value)
            elif not fixed and getattr(self, name) != value:  # (the legacy value itself: a config copied by replace)
                raise SystemExit(f"--{name.replace('_', '-')}: only {' and '.join(ERG_DESIGN_MODELS)} take the ERG's design options")

    def agent_config(self) -> AgentConfig:
        """The agent options of this run."""
        return AgentConfig.from_dict(asdict(self))


# What a resumed run must share with its checkpoint to continue it exactly.
RESUME_KEYS = (
    "model", "preset", "seed", "view_size", "max_candidates", "lr", "chunk", "ablate_instruction", "ablate_rgb", "ablate_depth",
    "detector", "lambda_g", "tau", "label_embedding", "finetune_rgb", "loop", "store_dtype", "lr_schedule",
    "erg_anchor", "erg_labels", "erg_mask", "erg_lg_on", "erg_scale",
)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Plumbing
# ---------------------------------------------------------------------------------------------
# Pretraining sizes when the run pretrains its own frozen parts: (poses per house, eval poses per house, epochs).
_PREDICTOR_SIZES = {"quick": (4, 2, 1), "demo": (40, 20, 4), "default": (100, 20, 12)}
_RGB_SIZES = {"quick": (4, 2, 1), "demo": (60, 20, 4), "default": (200, 60, 10)}


def _pretrain_once(cfg: TrainConfig, path: Path, run, config_class, sizes: dict, dist: Dist | None) -> None:
    """Run ``run(config_class(...))`` into ``path``'s folder unless it exists (rank 0 only; the others wait)."""
    if not path.exists() and (dist is None or dist.main):
        poses, eval_poses, epochs = sizes[cfg.preset]
        config = config_class(
            data=cfg.data,
            out=path.parent,
            poses_per_house=poses,
            eval_poses_per_house=eval_poses,
            view_size=cfg.view_size,
            epochs=epochs,
            seed=cfg.seed,
            threads=cfg.threads,
        )
        run(config, progress=cfg.preset != "quick")
    if dist is not None:
        dist.barrier()  # the other ranks wait for rank 0's file


def _predictor(cfg: TrainConfig, dist: Dist | None = None) -> Path:
    """The frozen waypoint predictor's file: ``--predictor``, or one pretrained into the run folder first."""
    path = cfg.predictor
    if path is None:
        path = cfg.out / "predictor" / "waypoint_predictor.pt"
        _pretrain_once(cfg, path, pretrain, PretrainConfig, _PREDICTOR_SIZES, dist)
    return path


def _rgb_encoder(cfg: TrainConfig, dist: Dist | None = None) -> Path | None:
    """The RGB encoder to start from: ``--rgb-encoder``, one pretrained into the run folder, or None (from scratch)."""
    if cfg.rgb_encoder is not None or cfg.finetune_rgb:
        return cfg.rgb_encoder
    path = cfg.out / "rgb" / "rgb_encoder.pt"
    _pretrain_once(cfg, path, pretrain_rgb, RGBPretrainConfig, _RGB_SIZES, dist)
    return path


def read_rgb_encoder(path: Path, device: str = "cpu") -> dict:
    """The file of an RGB encoder (``python -m tinav.agent.pretrain_rgb``); one line naming ``path`` if it is not one."""
    state = torch_load(path, "an RGB encoder checkpoint (python -m tinav.agent.pretrain_rgb)", device)
    if not isinstance(state, dict) or not isinstance(state.get("model"), dict):
        raise SystemExit(f"{path}: not an RGB encoder checkpoint (no 'model' entry)")
    return state


def load_rgb_encoder(agent, path: Path, device: str) -> None:
    """Load ``path``'s encoder (``python -m tinav.agent.pretrain_rgb``) into the agent's RGB CNN; one line if it is not one."""
    state = read_rgb_encoder(path, device)
    try:
        agent.rgb.load_state_dict(state["model"])
    except Exception as e:
        raise SystemExit(f"{path}: not an RGB encoder checkpoint ({type(e).__name__})") from None


def scheduled_lr(cfg: TrainConfig, epoch: int, t: int, total: int) -> float:
    """The learning rate of the update after step ``t`` (of ``total``) of ``epoch`` (0-based), by ``cfg.lr_schedule``.

    The cosine falls from ``cfg.lr`` at the run's start to ``cfg.lr / 10`` at its last update.
    """
    if cfg.lr_schedule == "constant":
        return cfg.lr
    done = min((epoch + (t + 1) / max(total, 1)) / cfg.sizes.epochs, 1.0)
    end = cfg.lr / 10
    return end + 0.5 * (cfg.lr - end) * (1.0 + math.cos(math.pi * done))


def make_optimizer(cfg: TrainConfig, params) -> torch.optim.Optimizer:
    """The model's optimizer: AdamW (BG-CMA) or Adam (VLN-CE), at ``cfg.lr``."""
    kind = torch.optim.AdamW if model_spec(cfg.model).optimizer == "adamw" else torch.optim.Adam
    return kind(params, lr=cfg.lr)


def _epoch_seeds(cfg: TrainConfig, epoch: int, n: int, rank: int) -> list[int]:
    # One independent seed per row, epoch and rank: consecutive integers would let row i of
    # epoch e+1 replay row i+1 of epoch e.
    key = [cfg.seed, epoch] + ([rank] if rank else [])
    return [int(x) for x in np.random.SeedSequence(key).generate_state(n)]


class Updater:
    """Accumulates the loss of ``chunk`` steps, then backpropagates, averages over ranks and steps."""

    def __init__(self, cfg: TrainConfig, agent, opt, dist: Dist, epoch: int, total: int | None = None):
        self.cfg, self.agent, self.opt, self.dist, self.epoch = cfg, agent, opt, dist, epoch
        self.total = cfg.sizes.steps_per_epoch if total is None else total  # the epoch's steps
        self.loss, self.steps, self.losses = 0.0, 0, []
        self.bad: tuple[int, float] | None = None

    def _stop(self):
        where = f"at epoch {self.epoch + 1}, step {self.bad[0]}" if self.bad else "on another rank"
        value = f"{self.bad[1]}" if self.bad else "non-finite"
        raise SystemExit(f"training: loss became {value} {where}; lower --lr or check the data")

    def add(self, loss, t: int) -> bool:
        """Add step ``t``'s loss; True when an update was made (detach the recurrent state then)."""
        if not torch.isfinite(loss) and self.bad is None:
            self.bad = (t, loss.item())
            if self.dist.world == 1:
                self._stop()
        if self.bad is None:
            self.loss = self.loss + loss
            self.steps += 1
        if (t + 1) % self.cfg.chunk and t + 1 != self.total:
            return False
        if self.dist.world > 1:  # every rank stops together (one rank alone would leave the others in all_reduce)
            flag = torch.tensor([0.0 if self.bad is None else 1.0], device=self.dist.device)
            self.dist.dist.all_reduce(flag, op=self.dist.dist.ReduceOp.MAX)
            if flag.item() > 0:
                self._stop()
        if self.steps == 0:
            return False
        self.opt.zero_grad()
        with timing.section("backward"):
            (self.loss / self.steps).backward()
        with timing.section("optimizer"):
            self.dist.average_gradients(self.agent.params)
            torch.nn.utils.clip_grad_norm_(self.agent.params, 5.0)
            for group in self.opt.param_groups:
                group["lr"] = scheduled_lr(self.cfg, self.epoch, t, self.total)
            self.opt.step()
        self.losses.append(float(self.loss.item()))
        self.loss, self.steps = 0.0, 0
        return True

    def mean(self) -> float:
        return float(np.sum(self.losses) / max(self.total, 1))


# ---------------------------------------------------------------------------------------------
# The algorithm
# ---------------------------------------------------------------------------------------------
def imitation_loss(decision, target: np.ndarray, w: torch.Tensor, lg: GraphLoss | None, same_episode: np.ndarray, rng):
    """One step's loss: the ``w``-weighted cross-entropy against the oracle's ``target``, plus λ·L_G for +ERG agents.

    The cross-entropy is normalised by the step's weights; L_G runs over the rows still in the same episode.
    """
    per_row = torch.nn.functional.cross_entropy(decision.logits, torch.from_numpy(target), reduction="none")
    loss = (per_row * w).sum() / w.sum().clamp(min=1.0)
    if lg is not None:
        with timing.section("L_G"):
            loss = loss + lg.step(decision.nodes, decision.attention["erg"]["G"], same_episode, rng)
    return loss


def run_epoch(cfg: TrainConfig, agent, opt, env, text_feats, epoch: int, dist: Dist | None = None) -> dict:
    """One epoch of imitation, for every model; returns the mean loss, the oracle agreement, β (and L_G for +ERG)."""
    dist = dist or Dist(cfg.device)
    torch.manual_seed(cfg.seed * 1000 + epoch + 7919 * dist.rank)
    rng = np.random.default_rng([cfg.seed, epoch] + ([dist.rank] if dist.rank else []))
    n, rows = env.num_envs, np.arange(env.num_envs)
    obs, info = env.reset(seed=_epoch_seeds(cfg, epoch, n, dist.rank))
    roll = agent.rollout(n, text_feats)
    # Autoreset is NEXT_STEP: the step after an episode ends only resets it (its action is
    # ignored, so it carries no loss), and the step after that starts the new episode.
    pending = np.zeros(n, dtype=bool)
    fresh = np.ones(n, dtype=bool)
    beta = agent.teacher_beta(epoch)
    lg = GraphLoss(cfg.lambda_g, cfg.tau) if agent.spec.with_erg else None
    upd = Updater(cfg, agent, opt, dist, epoch)
    agree = []
    quiet = cfg.preset == "quick" or not dist.main
    for t in tqdm(range(cfg.sizes.steps_per_epoch), desc=f"epoch {epoch + 1}/{cfg.sizes.epochs}", leave=False, disable=quiet):
        view = env.privileged()
        decision = roll.decide(view, obs, info, fresh)
        with timing.section("oracle"):
            target = roll.oracle(view, rows, fresh)
        w = torch.from_numpy(roll.weights(target, fresh) * ~pending).float()
        loss = imitation_loss(decision, target, w, lg, ~fresh & ~pending, rng) + roll.aux_loss(decision, w)
        greedy = decision.logits.argmax(-1).numpy()
        agree.append(float(np.mean((greedy == target)[~pending])) if (~pending).any() else np.nan)
        act = np.where(rng.random(n) < beta, target, greedy)
        with timing.section("env: other (python)"):
            obs, _, term, trunc, info = env.step(roll.act(act))
        fresh, pending = pending, term | trunc
        if upd.add(loss, t):
            roll.detach()
            if lg is not None:
                lg.detach()
    out = {"loss": upd.mean(), "oracle_agreement": float(np.nanmean(agree)), "beta": beta}
    if lg is not None:
        out["loss_g"] = lg.mean()
    return out


def store_epoch(cfg: TrainConfig, agent, opt, data: StoreData, text_feats, epoch: int) -> dict:
    """One epoch over a feature store: every stored frame once, ``lanes`` episodes side by side, in a seeded order.

    The loss and the updates are the online loop's (:func:`imitation_loss`, truncated backpropagation
    every ``chunk`` steps); only the frames come from the store instead of the envs.
    """
    torch.manual_seed(cfg.seed * 1000 + epoch)
    rng = np.random.default_rng([cfg.seed, epoch])
    lanes = cfg.store_sizes.lanes
    replay = StoreReplay(data, lanes, rng.permutation(len(data.episode_id)))
    roll = agent.rollout(lanes, text_feats)
    lg = GraphLoss(cfg.lambda_g, cfg.tau) if agent.spec.with_erg else None
    upd = Updater(cfg, agent, opt, Dist(cfg.device), epoch, total=len(replay))
    agree = []
    steps = tqdm(replay, desc=f"epoch {epoch + 1}/{cfg.sizes.epochs} (store)", leave=False, disable=cfg.preset == "quick")
    for t, step in enumerate(steps):
        decision = replay.decide(roll, step)
        target = data.oracle[step.frame]
        loss = imitation_loss(decision, target, torch.from_numpy(step.weight), lg, ~step.fresh & step.active, rng)
        if step.active.any():
            agree.append(float(np.mean((decision.logits.argmax(-1).numpy() == target)[step.active])))
        if upd.add(loss, t):
            roll.detach()
            if lg is not None:
                lg.detach()
    out = {"loss": upd.mean(), "oracle_agreement": float(np.mean(agree)) if agree else float("nan")}
    if lg is not None:
        out["loss_g"] = lg.mean()
    return out


class InstructionTable:
    """MiniLM token features by episode id, computed once per episode from its token ids (a store's, or the split's).

    Each episode is encoded alone (no padding, no batch partners): its features are then the same
    bits whichever episodes a run asked for first, so a resumed run trains on the features an
    uninterrupted one did (padded batches differ in the last float bits with their composition).
    """

    def __init__(self, minilm: MiniLM):
        self.minilm = minilm
        self.feats: dict[int, np.ndarray] = {}

    def add(self, ids, tokens, progress: bool = False) -> dict[int, np.ndarray]:
        """Encode the episodes ``ids`` (with their ``tokens``) not seen yet; returns the whole table."""
        todo = {int(i): t for i, t in zip(ids, tokens) if int(i) not in self.feats}
        feats = self.minilm.tokens_of_ids(list(todo.values()), batch_size=1, progress=progress and len(todo) > 64)
        self.feats.update(zip(todo, feats))
        return self.feats


def _round_episodes(cfg: TrainConfig, train_eps: list, round_: int) -> list:
    """The train episodes collected in ``round_``: the preset's teacher-forced share, or a DAgger iteration's draw."""
    st = cfg.store_sizes
    n = (len(train_eps) if st.episodes is None else st.episodes) if round_ == 0 else st.dagger_episodes
    if n >= len(train_eps):
        return list(train_eps)
    pick = np.random.default_rng([cfg.seed, 104729, round_]).choice(len(train_eps), n, replace=False)
    return [train_eps[i] for i in np.sort(pick)]


def store_meta(cfg: TrainConfig, agent, predictor: Path | None, rgb: Path | None) -> dict:
    """What a store's frames depend on (a store is reused only when all of it matches) and their shapes."""
    spec = agent.spec
    probe = {
        "rgb": np.zeros((1, cfg.view_size, cfg.view_size, 3), np.uint8),
        "depth": np.zeros((1, cfg.view_size, cfg.view_size, 1), np.float32),
    }
    r, d = agent.features(probe)
    return {
        "dtype": cfg.store_dtype,
        "view_size": cfg.view_size,
        "train_split": sha256_file(split_path(cfg.data, "train")),
        "oracle": "reference path, nearest node ahead (LAW)" if spec.along_path else "geodesic (CMA)",
        # The DAgger rounds' frames depend on their beta = p^round: a store serves one p.
        "dagger_p": cfg.store_sizes.p,
        "predictor": sha256_file(predictor) if predictor is not None else None,
        "rgb_encoder": sha256_file(rgb) if rgb is not None else None,
        "nodes": spec.with_erg,
        "detector": f"{cfg.detector}, seed {cfg.seed}" if spec.semantic else None,
        "num_categories": NUM_CATEGORIES,
        "rgb_shape": list(r.shape[1:]),
        "depth_shape": list(d.shape[1:]),
        # Only SASRA's stores have the key, so the stores made before it still open.
        **({"semmap": True, "semmap_shape": [MAP_CELLS, MAP_CELLS]} if spec.semantic_map else {}),
    }


def _bytes_per_frame(meta: dict) -> int:
    item = np.dtype(meta["dtype"]).itemsize
    cells = int(np.prod(meta["rgb_shape"]) + np.prod(meta["depth_shape"]))
    semmap = int(np.prod(meta["semmap_shape"])) if meta.get("semmap") else 0
    return cells * item + (meta["num_categories"] * 3 * item if meta["nodes"] else 0) + semmap + 6


def open_store(cfg: TrainConfig, agent, predictor: Path, rgb: Path | None, train_eps: list) -> FeatureStore:
    """The run's store (``--store``, or ``out/store``), its expected size printed and checked against the free disk."""
    root = cfg.store or cfg.out / "store"
    meta = store_meta(cfg, agent, predictor, rgb)
    try:
        store = FeatureStore(root, meta)
    except ValueError as e:
        raise SystemExit(f"--store {root}: {e}") from None
    st = cfg.store_sizes
    tf = len(train_eps) if st.episodes is None else min(st.episodes, len(train_eps))
    episodes = tf + st.iterations * min(st.dagger_episodes, len(train_eps))
    steps = [len(e.gt_actions) for e in train_eps if e.gt_actions is not None] or [60]
    frames = int(episodes * np.mean(steps))
    need = frames * _bytes_per_frame(meta)
    free = shutil.disk_usage(root).free + store.disk_bytes()
    gib = need / 2**30
    print(f"feature store {root}: about {frames:,} frames ({episodes:,} episodes), {gib:.2f} GiB on disk and in memory", flush=True)
    if need > 0.9 * free:
        raise SystemExit(f"--store {root}: needs about {gib:.1f} GiB, {free / 2**30:.1f} GiB free (--store-dtype float16 halves it)")
    return store


def store_phase(cfg: TrainConfig, agent, env, store: FeatureStore, train_eps: list, table: InstructionTable, epoch: int) -> StoreData:
    """Collect whatever rounds epoch ``epoch`` needs and the store lacks (resumable), and load them."""
    st = cfg.store_sizes
    last = st.round_of(epoch)
    for k in range(last + 1):
        episodes = _round_episodes(cfg, train_eps, k)
        done = store.stored(k)
        todo = [e for e in episodes if e.episode_id not in done]
        if not todo:
            continue
        tokens = [table.minilm.token_ids(e.instruction_text) for e in todo]
        feats = table.add([e.episode_id for e in todo], tokens, progress=cfg.preset != "quick")
        by_id = dict(zip([e.episode_id for e in todo], tokens))
        collect(agent, env, todo, store, k, st.beta(k), by_id, feats, seed=cfg.seed, progress=cfg.preset != "quick")
    data = store.load(rounds=last + 1)
    table.add(data.episode_id, data.tokens, progress=cfg.preset != "quick")
    return data


def evaluate(cfg: TrainConfig, agent, split: str, episodes: int, text_feats, num_envs: int = 8) -> dict:
    """Greedy rollouts of the first ``episodes`` of ``split`` (batched, under the preset's step cap); the aggregated VLN-CE metrics."""
    env = agent.spec.make_env(cfg.data, split, min(num_envs, episodes), cfg.view_size, cfg.threads, cfg.sizes.eval_max_steps)
    ids = [e.episode_id for e in env.source.episodes[:episodes]]
    return aggregate(rollout(env, ids, PolicyActor(agent, text_feats), progress=cfg.preset != "quick", desc=f"eval {split}"))


# ---------------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------------
def _resume(cfg: TrainConfig, agent, opt, last: Path, log_path: Path, dist: Dist) -> tuple[int, float]:
    """Load ``last`` into the agent and the optimizer; the epoch to start at and the best selection SPL so far."""
    if not last.exists():
        raise SystemExit(f"--resume: {last} does not exist")
    ck = read_checkpoint(last, cfg.device)
    try:
        mine = _config_dict(cfg)
        theirs = {"lr_schedule": "constant", **ck["config"]}  # a run from before the option had a constant lr
        for key in RESUME_KEYS:
            if key in theirs and theirs[key] != mine[key]:
                hint = f"; pass --lr-schedule {theirs[key]} to continue it" if key == "lr_schedule" else ""
                raise ValueError(f"field 'config.{key}' is {theirs[key]!r}, this run has {mine[key]!r}{hint}")
        span, mine_span = (theirs.get("sizes") or {}).get("epochs"), mine["sizes"]["epochs"]
        if mine["lr_schedule"] == "cosine" and span is not None and span != mine_span:  # the cosine spans the run's epochs
            raise ValueError(f"field 'config.sizes.epochs' is {span!r}, this run has {mine_span!r} (a cosine lr spans the run's epochs)")
        agent.load_state_dict(ck["agent"])
        opt.load_state_dict(ck["optimizer"])
        start, best = ck["epoch"], ck["best_spl"]
    except Exception as e:
        first = str(e).splitlines()[0] if str(e) else ""
        raise SystemExit(f"{last}: cannot resume from this checkpoint ({type(e).__name__}: {first})") from None
    # Log rows of an epoch whose checkpoint was never written are dropped (it is rerun).
    if log_path.exists() and dist.main:
        kept = [line for line in log_path.read_text().splitlines() if line.strip() and json.loads(line)["epoch"] <= start]
        atomic_write(log_path, "".join(f"{line}\n" for line in kept))
    return start, best


def check(cfg: TrainConfig) -> None:
    """Check the flags, the named files and the run folder before any work (one-line errors)."""
    cli.check_flags(cfg)
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch sees no CUDA device here")
    cli.check_output_folder(cfg.out, "--out")
    cli.check_input_file(cfg.predictor, "--predictor")
    cli.check_input_file(cfg.rgb_encoder, "--rgb-encoder")
    if cfg.resume and not (cfg.out / "last.pt").exists():
        raise SystemExit(f"--resume: {cfg.out / 'last.pt'} does not exist")
    if cfg.loop == "store":
        if model_spec(cfg.model).store_presets is None:
            raise SystemExit(f"--loop store: {cfg.model} trains online only (the store is for the low-level models)")
        if cfg.finetune_rgb:
            raise SystemExit("--finetune-rgb: a feature store holds the frozen encoder's features; use --loop online")
        if cfg.store is not None and cfg.store.exists() and not (cfg.store / "meta.json").exists():
            raise SystemExit(f"--store {cfg.store}: exists and is not a feature store (no meta.json)")


def selection_split(data: Path, log_path: Path | None = None) -> str:
    """The split ``best.pt`` is picked on: ``val_select`` where the dataset has one (benchmark v2), else ``val_unseen``.

    So that the numbers reported on val_unseen are not chosen on val_unseen. A resumed run
    (``log_path``: its log) keeps the split its earlier epochs were picked on (``val_unseen`` for a
    log written before this choice existed).
    """
    if log_path is not None and log_path.exists():
        for line in log_path.read_text().splitlines():
            if line.strip():
                return json.loads(line).get("select_split", "val_unseen")
    if split_path(data, "val_select").exists() and read_split(data, "val_select")[0]:
        return "val_select"
    return "val_unseen"


def train(cfg: TrainConfig) -> dict:
    """Run (or resume) training; return the last log row."""
    check(cfg)
    dist = Dist(cfg.device)
    torch.set_num_threads(init_taichi(cfg.threads))
    spec = model_spec(cfg.model)
    last, log_path = cfg.out / "last.pt", cfg.out / "log.jsonl"
    # --- data and models --------------------------------------------------------------------
    train_eps, _ = read_split(cfg.data, "train")  # before pretraining: a bad dataset fails at once
    select = selection_split(cfg.data, log_path if cfg.resume else None)
    val_eps, _ = read_split(cfg.data, select)
    # The train env checks every train episode against its house, and the evaluated val episodes
    # are checked here: a refused episode fails now, not after pretraining or a whole epoch.
    env = spec.make_env(cfg.data, "train", cfg.sizes.num_envs, cfg.view_size, cfg.threads)
    check_episodes(val_eps[: cfg.sizes.eval_episodes], SceneStore(Path(cfg.data) / "scenes"), str(split_path(cfg.data, select)))
    if cfg.predictor is not None:
        load_predictor(cfg.predictor)  # a refused --predictor or --rgb-encoder, too, fails before the run folder exists
    if cfg.rgb_encoder is not None:
        read_rgb_encoder(cfg.rgb_encoder, cfg.device)
    cfg.out.mkdir(parents=True, exist_ok=True)  # only now: a refused dataset leaves no empty run folder
    if dist.main and not (cfg.resume and (cfg.out / "config.yaml").exists()):
        atomic_write(cfg.out / "config.yaml", config_yaml(cfg))
    board = tensorboard_writer(cfg) if dist.main else None
    if cfg.loop == "store" and dist.world > 1:
        raise SystemExit("--loop store: runs in one process (use --loop online under torchrun)")
    predictor_path = _predictor(cfg, dist)
    rgb_path = _rgb_encoder(cfg, dist)
    minilm = MiniLM()
    # Episode ids restart in every split: keep one feature table per split.
    train_feats = text_features(minilm, train_eps, progress=dist.main) if cfg.loop == "online" else None
    val_feats = text_features(minilm, val_eps[: cfg.sizes.eval_episodes], progress=dist.main)
    torch.manual_seed(cfg.seed)
    agent = spec.build(cfg.agent_config(), load_predictor(predictor_path)[0])
    if rgb_path is not None:
        load_rgb_encoder(agent, rgb_path, cfg.device)
    dist.broadcast(agent.params)
    opt = make_optimizer(cfg, agent.params)
    start, best = 0, -1.0
    if cfg.resume:
        start, best = _resume(cfg, agent, opt, last, log_path, dist)
    store = open_store(cfg, agent, predictor_path, rgb_path, train_eps) if cfg.loop == "store" else None
    table = InstructionTable(minilm)
    row: dict = {}
    # --- epochs -------------------------------------------------------------------------------
    for epoch in range(start, cfg.sizes.epochs):
        t0 = time.time()
        if store is None:
            stats = run_epoch(cfg, agent, opt, env, train_feats, epoch, dist)
        else:
            # VLN-CE's recipe: teacher-forced frames first, then each DAgger iteration's, trained over as a whole.
            data = store_phase(cfg, agent, env, store, train_eps, table, epoch)
            r = cfg.store_sizes.round_of(epoch)
            stats = store_epoch(cfg, agent, opt, data, table.feats, epoch)
            stats.update(round=r, beta=cfg.store_sizes.beta(r), store_frames=data.frames, store_mib=round(data.nbytes / 2**20, 1))
        if dist.world > 1:
            # Each rank learns from its own episodes; the averaged updates keep the weights equal.
            stats["rank_losses"] = dist.gather(stats["loss"])
            stats["rank_weight_spread"] = dist.spread(agent.params)
            stats["world_size"] = dist.world
        if dist.main:
            val = evaluate(cfg, agent, select, cfg.sizes.eval_episodes, val_feats, cfg.sizes.num_envs)
            row = {"epoch": epoch + 1, **stats, "select_split": select, **{f"{select}_{k}": v for k, v in val.items()}}
            row["seconds"] = round(time.time() - t0, 1)
            append_line(log_path, strict_json(row))
            if board is not None:
                for key, value in row.items():
                    if isinstance(value, (int, float)) and not isinstance(value, bool) and key != "epoch":
                        board.add_scalar(key, value, row["epoch"])
                board.flush()
            if val.get("spl", -1.0) > best:
                best = val["spl"]
                save_checkpoint(cfg.out / "best.pt", agent, opt, epoch + 1, best, _config_dict(cfg), dist.world)
            save_checkpoint(last, agent, opt, epoch + 1, best, _config_dict(cfg), dist.world)
            learning_curve(log_path, cfg.out / "curve.png")
        dist.barrier()
    dist.close()
    if board is not None:
        board.close()
    return row


def _options() -> list[str]:
    """The options a config file holds: every flag but ``--resume`` (a file starts a run; ``--resume`` continues one)."""
    return [f.name for f in fields(TrainConfig) if f.init and f.name != "resume"]


def config_yaml(cfg: TrainConfig) -> str:
    """The run's options as YAML: ``python -m tinav.train --config out/config.yaml`` starts the same run again."""
    import yaml  # lazy: only training runs and --config read YAML

    values = {k: (str(v) if isinstance(v, Path) else v) for k, v in ((k, getattr(cfg, k)) for k in _options())}
    return "# tinav.train options; python -m tinav.train --config THIS_FILE [--flag value ...] starts the run again\n" + yaml.safe_dump(
        values, sort_keys=False
    )


def config_defaults(argv: list[str]) -> tuple[TrainConfig | None, list[str]]:
    """``--config FILE`` in ``argv``: the options it holds as defaults (the other flags override them), and the rest of argv."""
    if "--config" not in argv:
        return None, argv
    k = argv.index("--config")
    if k + 1 >= len(argv) or argv[k + 1].startswith("--"):
        raise InputError("--config: expected a YAML file (a run folder's config.yaml)")
    path, rest = Path(argv[k + 1]), argv[:k] + argv[k + 2 :]
    import yaml  # lazy: only training runs and --config read YAML

    try:
        values = yaml.safe_load(path.read_text())
    except OSError as e:
        raise InputError(f"--config {path}: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise InputError(f"--config {path}: not YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(values, dict):
        raise InputError(f"--config {path}: expected a mapping of train options, got {type(values).__name__}")
    known = _options()
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise InputError(f"--config {path}: field {unknown[0]!r} is not a train option")
    paths = {"data", "out", "predictor", "rgb_encoder", "store"}
    values = {k: (Path(v) if k in paths and isinstance(v, str) else v) for k, v in values.items()}
    try:
        return TrainConfig(**values), rest
    except (TypeError, ValueError, KeyError) as e:
        raise InputError(f"--config {path}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None


def tensorboard_writer(cfg: TrainConfig):
    """A TensorBoard ``SummaryWriter`` on ``out/tensorboard``, or None (``--no-tensorboard``, or no tensorboard package)."""
    if not cfg.tensorboard:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter  # lazy: the optional tensorboard extra
    except ImportError:
        print("note: TensorBoard events not written (pip install 'tinav[tensorboard]'); log.jsonl has every row", file=sys.stderr)
        return None
    return SummaryWriter(str(cfg.out / "tensorboard"))


def _config_dict(cfg: TrainConfig) -> dict:
    d = asdict(cfg)
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in d.items()}


def resume_command(argv: list[str]) -> str:
    """The command line that continues the run ``argv`` (this process's arguments) from its ``last.pt``."""
    args = [a for a in argv if a != "--resume"]
    return shlex.join([Path(sys.executable).name, "-m", "tinav.train", *args, "--resume"])


def main(cfg: TrainConfig) -> dict:
    """Train and print the last log row (on rank 0; the other ranks of a torchrun job print nothing).

    Ctrl-C ends the run with one line on stderr naming its ``last.pt`` and the command that resumes
    it (exit status 130, as a shell reports an interrupted command); nothing half-written is left.
    """
    try:
        last_row = train(cfg)
    except KeyboardInterrupt:
        tqdm = sys.modules.get("tqdm")
        for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ())):
            bar.close()
        last = cfg.out / "last.pt"
        if last.exists():
            print(f"interrupted: {last} holds the last finished epoch; resume with: {resume_command(sys.argv[1:])}", file=sys.stderr)
        else:
            print(f"interrupted before the first epoch ended: no checkpoint in {cfg.out} to resume from", file=sys.stderr)
        raise SystemExit(130) from None
    if last_row:
        print(strict_json(last_row))
    return last_row


if __name__ == "__main__":
    cli.run(main, TrainConfig, defaults=config_defaults)
