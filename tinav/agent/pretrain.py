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

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from tqdm import tqdm

from tinav import cli
from tinav.agent.candidates import Camera, propose
from tinav.agent.encoders import WaypointPredictor
from tinav.agent.waypoints import ground_truth_waypoints, nms, target_heatmap, waypoint_metrics
from tinav.data import SceneStore, read_split
from tinav.envs.waypoint import VIEW_OFFSETS
from tinav.io import atomic_torch_save, atomic_write, strict_json
from tinav.runtime import init_taichi


@dataclass
class PretrainConfig:
    """Waypoint predictor pretraining."""

    data: Path
    """Dataset folder (its train and val_unseen houses are used)."""
    out: Path
    """Run folder: checkpoint, log and metrics."""
    poses_per_house: Annotated[int, cli.at_least(1)] = 100
    """Training poses per train house."""
    eval_poses_per_house: Annotated[int, cli.at_least(1)] = 20
    """Evaluation poses per val_unseen house."""
    view_size: Annotated[int, cli.at_least(16, 512)] = 64
    """Depth view size in pixels."""
    epochs: Annotated[int, cli.at_least(1)] = 12
    """Passes over the training poses."""
    batch_size: Annotated[int, cli.at_least(1)] = 32
    """Panoramas per update."""
    lr: Annotated[float, cli.above(0.0)] = 1e-3
    """Adam learning rate at the start; it decays to 0 on a cosine over the epochs."""
    grid: Annotated[int, cli.at_least(1, 4)] = 2
    """The depth CNN's pooled layout per view (1: global average pooling)."""
    eval_every: Annotated[int, cli.at_least(1)] = 3
    """Measure the predictor's val_unseen waypoint metrics every this many epochs (the curve in the log)."""
    max_candidates: Annotated[int, cli.at_least(1)] = 5
    """NMS keeps at most this many candidates (BG-CMA: 5; the Graph-CMA paper: 6)."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of poses, initialisation and batches."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi and torch threads (default: every core)."""
    max_houses: Annotated[int | None, cli.at_least(1)] = None
    """Use at most this many train houses (for quick runs)."""


def split_houses(data: Path, split: str, limit: int | None = None) -> list:
    """The houses of ``split`` (at most ``limit``), in scene-id order."""
    episodes, _ = read_split(data, split)
    ids = sorted({e.scene_id for e in episodes})[:limit]
    store = SceneStore(data / "scenes")
    return [store.get(i) for i in ids]


def fit(
    opt: torch.optim.Optimizer,
    loss_of: Callable[[np.ndarray], torch.Tensor],
    samples: int,
    cfg,
    rng: np.random.Generator,
    what: str,
    progress: bool,
    before_epoch: Callable[[], None] | None = None,
    after_epoch: Callable[[int], dict | None] | None = None,
) -> list[dict]:
    """``cfg.epochs`` passes of shuffled minibatches of ``cfg.batch_size`` over ``samples`` samples; the log per epoch.

    ``loss_of(indices)`` is the loss of a batch; a non-finite loss stops with a one-line error naming ``what``.
    ``after_epoch(epoch)`` runs after each pass (1-based); what it returns joins that epoch's log row.
    """
    t0 = time.time()
    log = []
    steps = math.ceil(samples / cfg.batch_size)
    for epoch in range(cfg.epochs):
        if before_epoch is not None:
            before_epoch()
        order = rng.permutation(samples)
        losses = []
        for b in tqdm(range(steps), desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not progress, leave=False):
            loss = loss_of(order[b * cfg.batch_size : (b + 1) * cfg.batch_size])
            if not torch.isfinite(loss):
                raise SystemExit(f"{what}: loss became {loss.item()} at epoch {epoch + 1}, batch {b}; lower --lr")
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        row = {"epoch": epoch + 1, "loss": float(np.mean(losses)), "seconds": round(time.time() - t0, 1)}
        if after_epoch is not None:
            row.update(after_epoch(epoch + 1) or {})
        log.append(row)
    return log


def write_result(out: Path, checkpoint: str, state: dict, cfg, log: list[dict], metrics: dict) -> dict:
    """Write ``out/checkpoint`` (``state`` plus the config) and ``out/metrics.json`` atomically; return the result."""
    result = {"config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(cfg).items()}, "log": log, "val_unseen": metrics}
    atomic_torch_save({**state, "config": result["config"]}, out / checkpoint)
    atomic_write(out / "metrics.json", strict_json(result, indent=1) + "\n")
    return result


def make_samples(scenes, poses_per_house: int, view_size: int, rng: np.random.Generator, threads: int | None = None):
    """Depth panoramas ``(M, 12, S, S, 1)`` float16, targets ``(M, 120, 12)`` float32, and the poses."""
    from tinav.render import Renderer  # lazy: pulls taichi, which importing this module for its helpers does not need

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
    """BG-CMA's waypoint metrics, averaged over poses.

    Of the model's NMS peaks (``predictor``), of the candidates the agents get (``candidates``: the
    peaks cut to the free space the depth panorama shows, ``tinav.agent.candidates``), and of the
    fixed baseline.
    """
    model.eval()
    with torch.no_grad():
        probs = torch.sigmoid(model(torch.from_numpy(depth.astype(np.float32)))).numpy()
    fixed = np.stack([np.arange(max_candidates) * (2 * math.pi / max_candidates), np.full(max_candidates, 1.5)], axis=1)
    rows = {"predictor": [], "candidates": [], "fixed": []}
    for b in range(0, len(depth), 64):
        cands = propose(model, depth[b : b + 64], max_candidates, Camera())
        for i, (prob, (scene, p, h, gt)) in enumerate(zip(probs[b : b + 64], poses[b : b + 64])):
            rows["predictor"].append(waypoint_metrics(scene, p, h, nms(prob, max_candidates)[:, :2], gt))
            cut = np.stack([cands.heading[i], cands.distance[i]], 1)[cands.mask[i]]
            rows["candidates"].append(waypoint_metrics(scene, p, h, cut, gt))
            rows["fixed"].append(waypoint_metrics(scene, p, h, fixed, gt))
    return {name: {k: float(np.nanmean([r[k] for r in rs])) for k in rs[0]} for name, rs in rows.items()}


def pretrain(cfg: PretrainConfig, progress: bool = True) -> dict:
    """Train the predictor; return (and write) the evaluation metrics."""
    cli.check_flags(cfg)
    cli.check_output_folder(cfg.out, "--out")
    threads = init_taichi(cfg.threads)
    torch.set_num_threads(threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    cfg.out.mkdir(parents=True, exist_ok=True)
    train_houses = split_houses(cfg.data, "train", cfg.max_houses)
    train_d, train_t, _ = make_samples(train_houses, cfg.poses_per_house, cfg.view_size, rng, cfg.threads)
    eval_d, _, eval_poses = make_samples(split_houses(cfg.data, "val_unseen"), cfg.eval_poses_per_house, cfg.view_size, rng, cfg.threads)
    model = WaypointPredictor(grid=cfg.grid)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.epochs)

    def loss_of(idx: np.ndarray) -> torch.Tensor:
        pred = torch.sigmoid(model(torch.from_numpy(train_d[idx].astype(np.float32))))
        return torch.mean((pred - torch.from_numpy(train_t[idx])) ** 2)

    def after_epoch(epoch: int) -> dict | None:
        schedule.step()
        if epoch % cfg.eval_every and epoch != cfg.epochs:
            return None
        return evaluate(model, eval_d, eval_poses, cfg.max_candidates)["predictor"]  # no draw from rng: weights unchanged

    log = fit(opt, loss_of, len(train_d), cfg, rng, "waypoint pretraining", progress, before_epoch=model.train, after_epoch=after_epoch)
    metrics = evaluate(model, eval_d, eval_poses, cfg.max_candidates)
    return write_result(cfg.out, "waypoint_predictor.pt", {"model": model.state_dict()}, cfg, log, metrics)


# A training run that pretrains its own predictor: (poses per house, eval poses per house, epochs) by its preset.
RUN_SIZES = {"quick": (4, 2, 1), "demo": (40, 20, 4), "default": (100, 20, 12)}


def pretrain_once(run: Callable, config_class, path: Path, sizes: tuple[int, int, int], cfg, dist=None) -> None:
    """Run ``run(config_class(...))`` into ``path``'s folder for a training run ``cfg`` unless it exists.

    Only the main rank pretrains; with a ``dist`` (``tinav.distributed.Dist``) the others wait at a
    barrier for its file. ``sizes``: poses per house, eval poses per house and epochs.
    """
    if not path.exists() and (dist is None or dist.main):
        poses, eval_poses, epochs = sizes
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


def main(cfg: PretrainConfig) -> dict:
    """Pretrain and print the val_unseen metrics."""
    result = pretrain(cfg)
    print(strict_json(result["val_unseen"], indent=1))
    return result


if __name__ == "__main__":
    cli.run(main, PretrainConfig)
