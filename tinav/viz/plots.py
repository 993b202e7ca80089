"""Matplotlib figures: the learning curve of a training run and the per-decision explain figure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def learning_curve(log_path: Path, out: Path) -> None:
    """Plot a training log (``log.jsonl``: one JSON row per epoch) to the PNG ``out``, atomically.

    Left: the imitation loss per epoch; right: the selection split's SR and SPL per epoch (0 where not evaluated).
    """
    import matplotlib  # lazy: heavy, and the Agg backend must be chosen before pyplot loads

    matplotlib.use("Agg")  # headless: files only, never a window
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
    fig, ax = plt.subplots(1, 2, figsize=(8, 3))
    ep = [r["epoch"] for r in rows]
    ax[0].plot(ep, [r["loss"] for r in rows], marker="o")
    ax[0].set_xlabel("epoch")
    ax[0].set_ylabel("imitation loss")
    split = rows[0].get("select_split", "val_unseen") if rows else "val_unseen"  # older logs: val_unseen
    ax[1].plot(ep, [r.get(f"{split}_success") or 0.0 for r in rows], marker="o", label="SR")
    ax[1].plot(ep, [r.get(f"{split}_spl") or 0.0 for r in rows], marker="o", label="SPL")
    ax[1].set_xlabel(f"epoch ({split})")
    ax[1].legend()
    fig.tight_layout()
    tmp = out.with_name(f".{out.stem}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(out)


def explain_figure(
    path: Path, views: np.ndarray, chosen: int | None, labels: list[str], beta: np.ndarray, words: list[str], weights, top: int
) -> None:
    """One decision of a Graph-CMA agent as a PNG, atomically (like the Graph-CMA paper's Figure 5).

    Args:
        path: the PNG to write.
        views: ``(K, H, W, 3)`` uint8 RGB views of the valid candidates.
        chosen: index of the chosen candidate (framed in red), or None (STOP).
        labels: one name per object category.
        beta: ``(C,)`` attention over the categories; the ``top`` largest are drawn as bars.
        words: the instruction's whitespace words.
        weights: ``(len(words),)`` text attention per word (shaded relative to its max), or None.
        top: how many categories to show.
    """
    import matplotlib  # lazy: heavy, and the Agg backend must be chosen before pyplot loads

    matplotlib.use("Agg")  # headless: files only, never a window
    import matplotlib.pyplot as plt

    k = len(views)
    fig = plt.figure(figsize=(2.2 * max(k, 4), 6.2))
    grid = fig.add_gridspec(2, max(k, 4), height_ratios=[1, 1.3])
    for j in range(k):
        ax = fig.add_subplot(grid[0, j])
        ax.imshow(views[j])
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"candidate {j}" + (" (chosen)" if j == chosen else ""), fontsize=9, color="tab:red" if j == chosen else "black")
        if j == chosen:
            for s in ax.spines.values():
                s.set_color("tab:red")
                s.set_linewidth(3)
    ax = fig.add_subplot(grid[1, : max(k, 4) // 2])
    order = np.argsort(-beta)[:top][::-1]
    ax.barh([labels[i] for i in order], beta[order], color="tab:orange")
    ax.set_xlabel("attention over object categories (Ô = Attn(Ĉ, O))")
    ax.tick_params(labelsize=8)
    ax = fig.add_subplot(grid[1, max(k, 4) // 2 :])
    ax.axis("off")
    w = np.asarray(weights if weights is not None else np.zeros(len(words)), float)
    w = w / w.max() if w.max() > 0 else w
    x, y = 0.0, 0.95
    for word, a in zip(words, w):
        if x + 0.012 * (len(word) + 1) > 1.0:
            x, y = 0.0, y - 0.09
        ax.text(
            x, y, word, fontsize=9, transform=ax.transAxes, bbox={"facecolor": (1.0, 0.55, 0.0, float(a)), "edgecolor": "none", "pad": 1}
        )
        x += 0.012 * (len(word) + 1)
    ax.set_title("instruction, shaded by text attention", fontsize=9)
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)
