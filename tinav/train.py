"""Training by imitation: ``python -m tinav.train --model bg-cma --data DATA --out RUN``.

Work in progress: the BG-CMA baseline trains here (waypoint predictor pretraining, then the
policy with BG-CMA's oracle and schedule sampling); CMA, DDP and the evaluation CLI follow.

Determinism and resume: every epoch re-seeds its environments and its sampling from
``(seed, epoch)``, and a checkpoint is written atomically after each epoch with the model, the
optimizer and the epoch, so ``--resume`` continues exactly where the last epoch ended.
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
    "quick": Preset(epochs=2, steps_per_epoch=6, num_envs=2, eval_episodes=4),
    "default": Preset(epochs=15, steps_per_epoch=400, num_envs=8, eval_episodes=200),
}


@dataclass
class TrainConfig:
    """Imitation learning of a VLN-CE agent in tinav."""

    data: Path
    """Dataset folder (``python -m tinav.data generate``)."""
    out: Path
    """Run folder: checkpoints, ``log.jsonl``, ``curve.png``."""
    model: Literal["bg-cma"] = "bg-cma"
    """Which agent."""
    preset: Literal["default", "quick"] = "default"
    """Run size (``quick`` is a smoke run of seconds)."""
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
    chunk: int = 10
    """Decision steps per update (truncated backpropagation through time)."""
    predictor: Path | None = None
    """Pretrained waypoint predictor (``python -m tinav.agent.pretrain``); None: pretrain it first."""
    ablate_instruction: bool = False
    """Train without the instruction."""
    ablate_rgb: bool = False
    """Train without RGB."""
    ablate_depth: bool = False
    """Train without depth features in the policy."""
    resume: bool = False
    """Continue from ``out/last.pt``."""
    epochs: int | None = None
    """Override the preset's number of epochs."""
    threads: int | None = None
    """Taichi and torch threads (default: every core)."""
    sizes: Preset = field(init=False)

    def __post_init__(self) -> None:
        """Derive the run sizes from the preset."""
        self.sizes = PRESETS[self.preset]
        if self.epochs is not None:
            if self.epochs < 1:
                raise ValueError(f"--epochs must be >= 1, got {self.epochs}")
            self.sizes = Preset(self.epochs, self.sizes.steps_per_epoch, self.sizes.num_envs, self.sizes.eval_episodes)


# ---------------------------------------------------------------------------------------------
# Plumbing
# ---------------------------------------------------------------------------------------------
def _atomic_torch_save(obj, path: Path) -> None:
    import torch

    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    tmp.replace(path)


def _text_features(minilm, episodes, progress: bool = True) -> dict[int, np.ndarray]:
    from tqdm import tqdm

    return {e.episode_id: minilm.tokens(e.instruction_text) for e in tqdm(episodes, desc="instruction features", disable=not progress)}


def _batch_text(feats: dict[int, np.ndarray], ids) -> tuple:
    import torch

    arrs = [feats[int(i)] for i in ids]
    m = max(len(a) for a in arrs)
    out = np.zeros((len(arrs), m, arrs[0].shape[1]), np.float32)
    mask = np.zeros((len(arrs), m), bool)
    for k, a in enumerate(arrs):
        out[k, : len(a)] = a
        mask[k, : len(a)] = True
    return torch.from_numpy(out), torch.from_numpy(mask)


class Agent:
    """The BG-CMA agent: frozen predictor and depth encoder, trainable RGB encoder and policy."""

    def __init__(self, cfg: TrainConfig, predictor):
        import torch

        from tinav.agent.models import RGBEncoder
        from tinav.agent.policy import WaypointCMA

        self.cfg = cfg
        self.predictor = predictor.eval()
        for p in self.predictor.parameters():
            p.requires_grad_(False)
        self.rgb = RGBEncoder(256)
        self.policy = WaypointCMA(ablate_instruction=cfg.ablate_instruction, ablate_rgb=cfg.ablate_rgb, ablate_depth=cfg.ablate_depth)
        self.params = list(self.rgb.parameters()) + list(self.policy.parameters())
        self.torch = torch

    def state_dict(self) -> dict:
        return {"rgb": self.rgb.state_dict(), "policy": self.policy.state_dict(), "predictor": self.predictor.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        self.rgb.load_state_dict(d["rgb"])
        self.policy.load_state_dict(d["policy"])
        self.predictor.load_state_dict(d["predictor"])

    def step(self, obs, cands, text, text_mask, prev_heading, h, not_done):
        """Logits ``(N, K + 1)`` and the new state for one decision of N agents."""
        torch = self.torch
        n, k = cands.mask.shape
        idx = torch.from_numpy(cands.view)
        rgb_views = torch.from_numpy(obs["rgb"])[torch.arange(n)[:, None], idx]  # (N, K, H, W, 3)
        depth_views = torch.from_numpy(obs["depth"])[torch.arange(n)[:, None], idx].float()
        rgb_f = self.rgb(rgb_views.reshape(n * k, *rgb_views.shape[2:])).reshape(n, k, -1)
        with torch.no_grad():
            depth_f = self.predictor.depth(depth_views.reshape(n * k, *depth_views.shape[2:])).reshape(n, k, -1)
        v = self.policy.candidates(rgb_f, depth_f, torch.from_numpy(cands.heading).float())
        c = self.policy.text(text, text_mask)
        return self.policy(c, text_mask, v, torch.from_numpy(cands.mask), prev_heading, h, not_done)


def _make_env(cfg: TrainConfig, split: str, n: int):
    import gymnasium as gym

    import tinav.envs  # noqa: F401

    return gym.make_vec(
        "tinav/VLNCE-Waypoint-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        data=cfg.data,
        split=split,
        width=cfg.view_size,
        height=cfg.view_size,
        threads=cfg.threads,
    )


def _load_predictor(cfg: TrainConfig):
    import torch

    from tinav.agent.models import WaypointPredictor
    from tinav.agent.pretrain import PretrainConfig, pretrain

    path = cfg.predictor
    if path is None:
        path = cfg.out / "predictor" / "waypoint_predictor.pt"
        if not path.exists():
            quick = cfg.preset == "quick"
            pretrain(
                PretrainConfig(
                    data=cfg.data,
                    out=path.parent,
                    poses_per_house=4 if quick else 40,
                    eval_poses_per_house=2 if quick else 20,
                    view_size=cfg.view_size,
                    epochs=1 if quick else 8,
                    seed=cfg.seed,
                    threads=cfg.threads,
                ),
                progress=not quick,
            )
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
def run_epoch(cfg: TrainConfig, agent: Agent, opt, env, text_feats, epoch: int) -> dict:
    """One epoch of imitation with schedule sampling; returns the mean loss and oracle agreement."""
    import torch
    from tqdm import tqdm

    from tinav.agent.bgcma import oracle, propose, schedule_beta, to_env_actions

    torch.manual_seed(cfg.seed * 1000 + epoch)
    rng = np.random.default_rng([cfg.seed, epoch])
    n = env.num_envs
    core = env.unwrapped.core if hasattr(env, "unwrapped") else env.core
    # One independent seed per row and epoch: consecutive integers would let row i of epoch e+1
    # replay row i+1 of epoch e.
    obs, info = env.reset(seed=[int(x) for x in np.random.SeedSequence([cfg.seed, epoch]).generate_state(n)])
    h = torch.zeros(n, agent.policy.hidden)
    prev = torch.zeros(n)
    # Autoreset is NEXT_STEP: the step after an episode ends only resets it (its action is
    # ignored, so it carries no loss), and the step after that starts the new episode.
    pending = np.zeros(n, dtype=bool)
    fresh = np.ones(n, dtype=bool)
    beta = schedule_beta(epoch)
    losses, agree = [], []
    chunk_loss, chunk_steps = 0.0, 0
    rows = np.arange(n)
    bar = tqdm(range(cfg.sizes.steps_per_epoch), desc=f"epoch {epoch + 1}/{cfg.sizes.epochs}", leave=False, disable=cfg.preset == "quick")
    for t in bar:
        cands = propose(agent.predictor, obs["depth"], cfg.max_candidates)
        text, tmask = _batch_text(text_feats, info["episode_id"])
        prev = torch.where(torch.from_numpy(fresh), torch.zeros(n), prev)
        logits, h, _ = agent.step(obs, cands, text, tmask, prev, h, torch.from_numpy(~fresh).float())
        target = oracle(core, rows, cands)
        valid = torch.from_numpy(~pending).float()
        per_row = torch.nn.functional.cross_entropy(logits, torch.from_numpy(target), reduction="none")
        loss = (per_row * valid).sum() / valid.sum().clamp(min=1.0)
        if not torch.isfinite(loss):
            raise SystemExit(f"training: loss became {loss.item()} at epoch {epoch + 1}, step {t}; lower --lr or check the data")
        chunk_loss = chunk_loss + loss
        chunk_steps += 1
        greedy = logits.argmax(-1).numpy()
        agree.append(float(np.mean((greedy == target)[~pending])) if (~pending).any() else np.nan)
        act = np.where(rng.random(n) < beta, target, greedy)
        obs, _, term, trunc, info = env.step(to_env_actions(cands, act))
        k = cands.mask.shape[1]
        prev = torch.from_numpy(np.where(act >= k, 0.0, cands.heading[rows, np.minimum(act, k - 1)])).float()
        fresh, pending = pending, term | trunc
        if (t + 1) % cfg.chunk == 0 or t + 1 == cfg.sizes.steps_per_epoch:
            opt.zero_grad()
            (chunk_loss / chunk_steps).backward()
            torch.nn.utils.clip_grad_norm_(agent.params, 5.0)
            opt.step()
            losses.append(float(chunk_loss.item()))
            chunk_loss, chunk_steps = 0.0, 0
            h = h.detach()
    return {"loss": float(np.sum(losses) / cfg.sizes.steps_per_epoch), "oracle_agreement": float(np.nanmean(agree)), "beta": beta}


def evaluate(cfg: TrainConfig, agent: Agent, split: str, episodes: int, text_feats) -> dict:
    """Greedy rollouts on the first ``episodes`` of ``split``; the aggregated VLN-CE metrics."""
    import torch
    from tqdm import tqdm

    from tinav.agent.bgcma import propose, to_env_actions
    from tinav.metrics import aggregate

    env = _make_env(cfg, split, 1)
    core = env.unwrapped.core if hasattr(env, "unwrapped") else env.core
    ids = [e.episode_id for e in core.source.episodes[:episodes]]
    rows = []
    with torch.no_grad():
        for eid in tqdm(ids, desc=f"eval {split}", leave=False, disable=cfg.preset == "quick"):
            obs, info = env.reset(seed=0, options={"episode_id": eid})
            h, prev, nd = torch.zeros(1, agent.policy.hidden), torch.zeros(1), torch.zeros(1)
            for _ in range(25):
                cands = propose(agent.predictor, obs["depth"], cfg.max_candidates)
                text, tmask = _batch_text(text_feats, info["episode_id"])
                logits, h, _ = agent.step(obs, cands, text, tmask, prev, h, nd)
                act = logits.argmax(-1).numpy()
                obs, _, term, trunc, info = env.step(to_env_actions(cands, act))
                nd = torch.ones(1)
                k = cands.mask.shape[1]
                prev = torch.tensor([0.0 if act[0] >= k else cands.heading[0, act[0]]]).float()
                if term[0] or trunc[0]:
                    rows.append(
                        {key: float(info[key][0]) for key in ("trajectory_length", "navigation_error", "oracle_success", "success", "spl")}
                    )
                    break
    return aggregate(rows)


def train(cfg: TrainConfig) -> dict:
    """Run (or resume) training; return the last log row."""
    import torch

    from tinav.agent.text import MiniLM
    from tinav.data import load_split
    from tinav.runtime import init_taichi

    threads = init_taichi(cfg.threads)
    torch.set_num_threads(threads)
    cfg.out.mkdir(parents=True, exist_ok=True)
    # --- data and models --------------------------------------------------------------------
    predictor = _load_predictor(cfg)
    minilm = MiniLM()
    train_eps, _ = load_split(cfg.data / "train" / "train.json.gz")
    val_eps, _ = load_split(cfg.data / "val_unseen" / "val_unseen.json.gz")
    # Episode ids restart in every split: keep one feature table per split.
    train_feats = _text_features(minilm, train_eps)
    val_feats = _text_features(minilm, val_eps[: cfg.sizes.eval_episodes])
    torch.manual_seed(cfg.seed)
    agent = Agent(cfg, predictor)
    opt = torch.optim.Adam(agent.params, lr=cfg.lr)
    start, best = 0, -1.0
    last = cfg.out / "last.pt"
    if cfg.resume:
        if not last.exists():
            raise SystemExit(f"--resume: {last} does not exist")
        try:
            ck = torch.load(last, map_location="cpu", weights_only=False)
            agent.load_state_dict(ck["agent"])
            opt.load_state_dict(ck["optimizer"])
            start, best = ck["epoch"], ck["best_spl"]
            # Log rows of an epoch whose checkpoint was never written are dropped (it is rerun).
            log = cfg.out / "log.jsonl"
            if log.exists():
                from tinav.readme import atomic_write

                kept = [line for line in log.read_text().splitlines() if line.strip() and json.loads(line)["epoch"] <= start]
                atomic_write(log, "".join(f"{line}\n" for line in kept))
        except Exception as e:
            raise SystemExit(
                f"{last}: cannot resume from this checkpoint ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
            ) from None
    env = _make_env(cfg, "train", cfg.sizes.num_envs)
    log_path = cfg.out / "log.jsonl"
    row: dict = {}
    # --- epochs -------------------------------------------------------------------------------
    for epoch in range(start, cfg.sizes.epochs):
        t0 = time.time()
        stats = run_epoch(cfg, agent, opt, env, train_feats, epoch)
        val = evaluate(cfg, agent, "val_unseen", cfg.sizes.eval_episodes, val_feats)
        row = {"epoch": epoch + 1, **stats, **{f"val_unseen_{k}": v for k, v in val.items()}, "seconds": round(time.time() - t0, 1)}
        row = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}
        with log_path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        ck = {"agent": agent.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch + 1, "best_spl": best, "config": _config_dict(cfg)}
        if val.get("spl", -1.0) > best:
            best = ck["best_spl"] = val["spl"]
            _atomic_torch_save(ck, cfg.out / "best.pt")
        _atomic_torch_save(ck, last)
        _plot(log_path, cfg.out / "curve.png")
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
    print(json.dumps(train(tyro.cli(TrainConfig))))
