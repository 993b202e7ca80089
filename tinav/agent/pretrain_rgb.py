"""Pretraining of the RGB encoder on labels the simulator gives for free: ``python -m tinav.agent.pretrain_rgb``.

No ImageNet ResNet can be had offline here. Instead the small RGB CNN (``tinav.agent.encoders.RGBEncoder``)
learns, from single RGB views at random navigable poses in the train houses, to tell

- which of the 100 object categories are in view (multi-label: an instance covering at least
  ``min_pixels`` pixels of the semantic sensor), and
- which of the 10 room types the agent stands in,

with binary and categorical cross-entropy heads on its features. After training it reports, on
val_unseen houses, the room-type accuracy and the mean average precision of the categories, next to
the chance levels (the most frequent room type; each category's frequency), and writes
``rgb_encoder.pt``, whose ``model`` entry ``tinav.train --rgb-encoder`` loads into the agents' RGB CNN (frozen there,
unless ``--finetune-rgb``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from torch import nn

from tinav import cli
from tinav.agent.detect import scene_categories
from tinav.agent.encoders import RGBEncoder
from tinav.agent.pretrain import fit, split_houses, write_result
from tinav.io import strict_json, torch_load
from tinav.runtime import init_taichi
from tinav.scene.categories import NUM_CATEGORIES, ROOM_TYPES


@dataclass
class RGBPretrainConfig:
    """RGB encoder pretraining."""

    data: Path
    """Dataset folder (its train and val_unseen houses are used)."""
    out: Path
    """Run folder: ``rgb_encoder.pt`` and ``metrics.json``."""
    poses_per_house: Annotated[int, cli.at_least(1)] = 200
    """Training views per train house."""
    eval_poses_per_house: Annotated[int, cli.at_least(1)] = 60
    """Evaluation views per val_unseen house."""
    view_size: Annotated[int, cli.at_least(16, 512)] = 64
    """View size in pixels (the agents' default)."""
    min_pixels: Annotated[int, cli.at_least(1)] = 12
    """Pixels an instance must cover to count as in view."""
    epochs: Annotated[int, cli.at_least(1)] = 10
    """Passes over the training views."""
    batch_size: Annotated[int, cli.at_least(1)] = 64
    """Views per update."""
    lr: Annotated[float, cli.above(0.0)] = 1e-3
    """Adam learning rate."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of poses, initialisation and batches."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi and torch threads (default: every core)."""
    max_houses: Annotated[int | None, cli.at_least(1)] = None
    """Use at most this many train houses (for quick runs)."""


def make_views(scenes, poses: int, size: int, min_pixels: int, rng: np.random.Generator, threads: int | None = None):
    """RGB views ``(M, S, S, 3)`` uint8, multi-hot categories ``(M, U)`` and room-type indices ``(M,)``."""
    from tinav.render import Renderer  # lazy: pulls taichi

    renderer = Renderer(size, size, threads=threads)
    rgbs, cats, rooms = [], [], []
    for scene in scenes:
        pos = np.stack([scene.sample_navigable(rng) for _ in range(poses)])
        head = rng.uniform(-math.pi, math.pi, poses)
        out = renderer.render([scene] * poses, pos, head)
        lookup = scene_categories(scene)
        for k in range(poses):
            ids, counts = np.unique(out["semantic"][k], return_counts=True)
            y = np.zeros(NUM_CATEGORIES, np.float32)
            for i, c in zip(ids.tolist(), counts.tolist()):
                if i in lookup and c >= min_pixels:
                    y[lookup[i]] = 1.0
            cats.append(y)
            r = scene.room_at(pos[k, 0], pos[k, 2])
            rooms.append(ROOM_TYPES.index(scene.rooms[r].type) if r >= 0 else -1)
        rgbs.append(out["rgb"])
    keep = np.array(rooms) >= 0
    return np.concatenate(rgbs)[keep], np.stack(cats)[keep], np.array(rooms)[keep]


def average_precision(scores: np.ndarray, labels: np.ndarray) -> float:
    """Mean over categories with a positive of the average precision (area under the precision-recall steps)."""
    aps = []
    for s, y in zip(scores.T, labels.T):
        if y.sum() == 0:
            continue
        order = np.argsort(-s, kind="stable")
        hits = y[order]
        precision = np.cumsum(hits) / np.arange(1, len(hits) + 1)
        aps.append(float((precision * hits).sum() / hits.sum()))
    return float(np.mean(aps)) if aps else float("nan")


def pretrain_rgb(cfg: RGBPretrainConfig, progress: bool = True) -> dict:
    """Train the encoder and its heads; return (and write) the val_unseen metrics."""
    cli.check_flags(cfg)
    cli.check_output_folder(cfg.out, "--out")
    threads = init_taichi(cfg.threads)
    torch.set_num_threads(threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    cfg.out.mkdir(parents=True, exist_ok=True)
    train_houses, eval_houses = split_houses(cfg.data, "train", cfg.max_houses), split_houses(cfg.data, "val_unseen")
    x, y_cat, y_room = make_views(train_houses, cfg.poses_per_house, cfg.view_size, cfg.min_pixels, rng, cfg.threads)
    vx, vy_cat, vy_room = make_views(eval_houses, cfg.eval_poses_per_house, cfg.view_size, cfg.min_pixels, rng, cfg.threads)
    encoder = RGBEncoder(256)
    heads = nn.ModuleDict({"categories": nn.Linear(256, NUM_CATEGORIES), "room": nn.Linear(256, len(ROOM_TYPES))})
    opt = torch.optim.Adam(list(encoder.parameters()) + list(heads.parameters()), lr=cfg.lr)

    def loss_of(idx: np.ndarray) -> torch.Tensor:
        f = encoder(torch.from_numpy(x[idx]))
        loss = nn.functional.binary_cross_entropy_with_logits(heads["categories"](f), torch.from_numpy(y_cat[idx]))
        return loss + nn.functional.cross_entropy(heads["room"](f), torch.from_numpy(y_room[idx]))

    log = fit(opt, loss_of, len(x), cfg, rng, "RGB pretraining", progress)
    with torch.no_grad():
        f = torch.cat([encoder(torch.from_numpy(vx[i : i + 256])) for i in range(0, len(vx), 256)])
        cat_scores = torch.sigmoid(heads["categories"](f)).numpy()
        room_pred = heads["room"](f).argmax(-1).numpy()
    metrics = {
        "room_accuracy": float((room_pred == vy_room).mean()),
        "room_accuracy_chance": float(np.mean(vy_room == np.bincount(y_room, minlength=len(ROOM_TYPES)).argmax())),
        "category_map": average_precision(cat_scores, vy_cat),
        # Scores that ignore the image: a category's expected AP is then its share of positives.
        "category_map_chance": float(np.mean([p for p in vy_cat.mean(0) if p > 0])),
        "train_views": int(len(x)),
        "eval_views": int(len(vx)),
    }
    return write_result(cfg.out, "rgb_encoder.pt", {"model": encoder.state_dict(), "heads": heads.state_dict()}, cfg, log, metrics)


# A training run that pretrains its own RGB encoder: (poses per house, eval poses per house, epochs) by its preset.
RUN_SIZES = {"quick": (4, 2, 1), "demo": (60, 20, 4), "default": (200, 60, 10)}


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


def main(cfg: RGBPretrainConfig) -> dict:
    """Pretrain and print the val_unseen metrics."""
    result = pretrain_rgb(cfg)
    print(strict_json(result["val_unseen"], indent=1))
    return result


if __name__ == "__main__":
    cli.run(main, RGBPretrainConfig)
