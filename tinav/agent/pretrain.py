"""Pretraining of the waypoint predictor (and with it the depth encoder) on tinav's own houses.

Usage::

    python -m tinav.agent.pretrain --data DATA --out runs/waypoints

Samples are random navigable poses in the train houses: a 12-view depth panorama and the
Gaussian target heatmap of the ground-truth waypoints (``tinav.agent.waypoints``). The loss is
BG-CMA's: mean squared error between the predicted map (sigmoid of the logits) and the target.
After training, BG-CMA's waypoint metrics are measured on val_unseen houses, next to a fixed
baseline (five evenly spread waypoints at 1.5 m), and written to ``metrics.json``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import tyro

from tinav.agent.waypoints import ground_truth_waypoints, nms, target_heatmap, waypoint_metrics


@dataclass
class PretrainConfig:
    """Waypoint predictor pretraining."""

    data: Path
    """Dataset folder (its train and val_unseen houses are used)."""
    out: Path
    """Run folder: checkpoint, log and metrics."""
    poses_per_house: int = 40
    """Training poses per train house."""
    eval_poses_per_house: int = 20
    """Evaluation poses per val_unseen house."""
    view_size: int = 64
    """Depth view size in pixels."""
    epochs: int = 8
    """Passes over the training poses."""
    batch_size: int = 32
    """Panoramas per update."""
    lr: float = 1e-3
    """Adam learning rate."""
    max_candidates: int = 5
    """NMS keeps at most this many candidates (BG-CMA: 5; the Graph-CMA paper: 6)."""
    seed: int = 0
    """Seed of poses, initialisation and batches."""
    threads: int | None = None
    """Taichi and torch threads (default: every core)."""
    max_houses: int | None = None
    """Use at most this many train houses (for quick runs)."""


def _houses(data: Path, split: str, limit: int | None):
    from tinav.data import SceneStore, load_split

    episodes, _ = load_split(data / split / f"{split}.json.gz")
    ids = sorted({e.scene_id for e in episodes})[:limit]
    store = SceneStore(data / "scenes")
    return [store.get(i) for i in ids]


def make_samples(scenes, poses_per_house: int, view_size: int, rng: np.random.Generator, threads: int | None = None):
    """Depth panoramas ``(M, 12, S, S, 1)`` float16, targets ``(M, 120, 12)`` float32, and the poses."""
    from tinav.envs.waypoint import VIEW_OFFSETS
    from tinav.render import Renderer

    renderer = Renderer(view_size, view_size, threads=threads)
    depths, targets, poses = [], [], []
    for scene in scenes:
        pos = np.stack([scene.sample_navigable(rng) for _ in range(poses_per_house)])
        head = rng.uniform(-math.pi, math.pi, poses_per_house)
        views = renderer.render(
            [scene] * (poses_per_house * len(VIEW_OFFSETS)),
            np.repeat(pos, len(VIEW_OFFSETS), 0),
            (head[:, None] + VIEW_OFFSETS).ravel(),
            rgb=False,
        )["depth"]
        depths.append((views / renderer.max_depth).reshape(poses_per_house, len(VIEW_OFFSETS), view_size, view_size, 1).astype(np.float16))
        for p, h in zip(pos, head):
            gt = ground_truth_waypoints(scene, p, float(h))
            targets.append(target_heatmap(gt).astype(np.float32))
            poses.append((scene, p, float(h), gt))
    return np.concatenate(depths), np.stack(targets), poses


def evaluate(model, depth: np.ndarray, poses: list, max_candidates: int) -> dict[str, dict[str, float]]:
    """BG-CMA's waypoint metrics of the model and of the fixed baseline, averaged over poses."""
    import torch

    model.eval()
    with torch.no_grad():
        probs = torch.sigmoid(model(torch.from_numpy(depth.astype(np.float32)))).numpy()
    fixed = np.stack([np.arange(max_candidates) * (2 * math.pi / max_candidates), np.full(max_candidates, 1.5)], axis=1)
    rows = {"predictor": [], "fixed": []}
    for prob, (scene, p, h, gt) in zip(probs, poses):
        cand = nms(prob, max_candidates)[:, :2]
        rows["predictor"].append(waypoint_metrics(scene, p, h, cand, gt))
        rows["fixed"].append(waypoint_metrics(scene, p, h, fixed, gt))
    return {name: {k: float(np.nanmean([r[k] for r in rs])) for k in rs[0]} for name, rs in rows.items()}


def pretrain(cfg: PretrainConfig, progress: bool = True) -> dict:
    """Train the predictor; return (and write) the evaluation metrics."""
    import torch
    from tqdm import tqdm

    from tinav.agent.models import WaypointPredictor
    from tinav.readme import atomic_write
    from tinav.runtime import init_taichi

    threads = init_taichi(cfg.threads)
    torch.set_num_threads(threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    cfg.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    train_d, train_t, _ = make_samples(_houses(cfg.data, "train", cfg.max_houses), cfg.poses_per_house, cfg.view_size, rng, cfg.threads)
    eval_d, _, eval_poses = make_samples(_houses(cfg.data, "val_unseen", None), cfg.eval_poses_per_house, cfg.view_size, rng, cfg.threads)
    model = WaypointPredictor()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    log = []
    steps = math.ceil(len(train_d) / cfg.batch_size)
    for epoch in range(cfg.epochs):
        model.train()
        order = rng.permutation(len(train_d))
        losses = []
        for b in tqdm(range(steps), desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not progress, leave=False):
            idx = order[b * cfg.batch_size : (b + 1) * cfg.batch_size]
            pred = torch.sigmoid(model(torch.from_numpy(train_d[idx].astype(np.float32))))
            loss = torch.mean((pred - torch.from_numpy(train_t[idx])) ** 2)
            if not torch.isfinite(loss):
                raise SystemExit(f"waypoint pretraining: loss became {loss.item()} at epoch {epoch + 1}, batch {b}; lower --lr")
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        log.append({"epoch": epoch + 1, "loss": float(np.mean(losses)), "seconds": round(time.time() - t0, 1)})
    metrics = evaluate(model, eval_d, eval_poses, cfg.max_candidates)
    result = {"config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(cfg).items()}, "log": log, "val_unseen": metrics}
    ckpt = cfg.out / "waypoint_predictor.pt"
    tmp = ckpt.with_name(f".{ckpt.name}.tmp")
    torch.save({"model": model.state_dict(), "config": result["config"]}, tmp)
    tmp.replace(ckpt)
    atomic_write(cfg.out / "metrics.json", json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    out = pretrain(tyro.cli(PretrainConfig))
    print(json.dumps(out["val_unseen"], indent=1))
