"""What a Graph-CMA agent looked at: ``python -m tinav.agent.explain --checkpoint CKPT --data DATA --episode ID --out DIR``.

Plays one episode greedily with a trained ``graph-cma`` checkpoint and dumps, for every decision:

- the candidate waypoints (heading, distance) and the choice;
- the ERG: the detected categories with their confidence and view heading (the non-zero nodes of
  ``X``), and ``Z`` (``U × U``, in ``erg.npz``);
- the attention over the object categories: ``β`` (``Ō = Attn(h_{t-1}, O)``'s weights) and the
  text-conditioned one (``Ô = Attn(Ĉ_t, O)``'s, the one the figure shows), and the text attention over
  the instruction's words.

It writes ``erg.json`` (all but ``Z``), ``erg.npz`` (``Z`` and both object attentions per decision) and, like the
Graph-CMA paper's Figure 5, one PNG per decision: the candidate views (the chosen one framed), the
most attended object categories, and the instruction with its words shaded by text attention.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro


@dataclass
class ExplainConfig:
    """Dump a Graph-CMA agent's ERG and attention over one episode."""

    checkpoint: Path
    """A trained ``graph-cma`` checkpoint."""
    data: Path
    """Dataset folder."""
    out: Path
    """Folder for ``erg.json``, ``erg.npz`` and ``decision_*.png``."""
    split: str = "val_unseen"
    """Which split."""
    episode: int | None = None
    """Episode id (default: the split's first)."""
    top: int = 10
    """Object categories shown per decision."""
    threads: int | None = None
    """Taichi and torch threads."""


def _figure(path: Path, views: np.ndarray, chosen: int | None, labels: list[str], beta: np.ndarray, words: list[str], weights, top: int):
    import matplotlib

    matplotlib.use("Agg")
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


def waypoint_session(checkpoint: Path, data: Path, split: str, threads: int | None, what: str, models=("graph-cma",)):
    """Taichi and torch threads, a waypoint checkpoint (one of ``models``), the split's episodes and its waypoint env.

    Returns ``(agent, train config, episodes, make_env)``; ``make_env(n)`` builds an ``n``-env vector env (with
    the semantic sensor for ``graph-cma``'s detector).

    Raises:
        SystemExit: one line naming the checkpoint (not one of ``models``) or the missing split file.
    """
    import gymnasium as gym
    import torch

    import tinav.envs  # noqa: F401
    from tinav.data import load_split
    from tinav.eval import load_checkpoint
    from tinav.runtime import init_taichi

    torch.set_num_threads(init_taichi(threads))
    agent, tcfg = load_checkpoint(checkpoint)
    if tcfg.model not in models:
        raise SystemExit(f"{checkpoint}: a {tcfg.model!r} checkpoint; {what} needs a {' or '.join(models)} one")
    split_file = data / split / f"{split}.json.gz"
    if not split_file.is_file():
        raise SystemExit(f"{split_file}: no such split file (--data {data} --split {split})")

    def make_env(n: int):
        return gym.make_vec(
            "tinav/VLNCE-Waypoint-v0",
            num_envs=n,
            vectorization_mode="vector_entry_point",
            data=data,
            split=split,
            width=tcfg.view_size,
            height=tcfg.view_size,
            semantic=tcfg.model == "graph-cma",
        )

    return agent, tcfg, load_split(split_file)[0], make_env


def explain(cfg: ExplainConfig) -> dict:
    """Play the episode and write the dumps; return the JSON document."""
    from tinav.agent.actors import WaypointPolicyActor
    from tinav.agent.text import MiniLM
    from tinav.demo import token_words, word_weights
    from tinav.readme import atomic_write
    from tinav.scene.categories import CATEGORY_NAMES
    from tinav.train import _text_features

    agent, tcfg, episodes, make_env = waypoint_session(cfg.checkpoint, cfg.data, cfg.split, cfg.threads, "explain (the ERG)")
    ep = episodes[0] if cfg.episode is None else next((e for e in episodes if e.episode_id == cfg.episode), None)
    if ep is None:
        raise SystemExit(f"{cfg.data / cfg.split / f'{cfg.split}.json.gz'}: no episode with id {cfg.episode}")
    minilm = MiniLM()
    actor = WaypointPolicyActor(agent, _text_features(minilm, [ep], False), tcfg.max_candidates)
    env = make_env(1)
    cfg.out.mkdir(parents=True, exist_ok=True)
    words = ep.instruction_text.split()
    tokenizer = getattr(minilm, "tokenizer", None)
    obs, info = env.reset(seed=0, options={"episode_id": ep.episode_id})
    fresh = np.array([True])
    decisions, zs, betas = [], [], []
    while True:
        actions = actor.act(env, obs, info, fresh)
        last = actor.last
        cands, choice = last["candidates"], int(last["choice"][0])
        valid = np.flatnonzero(cands.mask[0])
        nodes = last["erg"]["nodes"][0]
        beta = last["erg"]["beta"][0]
        z = last["attention"]["erg"]["Z"][0].detach().cpu().numpy()
        beta_text = last["attention"]["objects_text"][0].detach().cpu().numpy()  # Ô's weights, keyed by the text
        text = last["attention"]["text"][0].detach().cpu().numpy()
        ww = word_weights(text, token_words(ep.instruction_text, len(text), tokenizer), len(words))
        detected = np.flatnonzero(nodes[:, 2] > 0)
        order = np.argsort(-beta_text)[: cfg.top]
        d = {
            "decision": len(decisions),
            "candidates": [{"heading": float(cands.heading[0, j]), "distance": float(cands.distance[0, j])} for j in valid],
            "choice": "STOP" if choice >= cands.mask.shape[1] else int(choice),
            "detected": [
                {"category": CATEGORY_NAMES[u], "confidence": float(nodes[u, 2]), "heading": float(np.arctan2(nodes[u, 0], nodes[u, 1]))}
                for u in detected
            ],
            "top_objects": [{"category": CATEGORY_NAMES[u], "text": float(beta_text[u]), "beta": float(beta[u])} for u in order],
            "text_attention": [{"word": w, "weight": float(a)} for w, a in zip(words, ww)],
        }
        decisions.append(d)
        zs.append(z)
        betas.append(np.stack([beta, beta_text]))
        views = obs["rgb"][0, cands.view[0, valid]]
        chosen = int(np.flatnonzero(valid == choice)[0]) if choice in valid else None
        _figure(cfg.out / f"decision_{len(decisions) - 1:02d}.png", views, chosen, list(CATEGORY_NAMES), beta_text, words, ww, cfg.top)
        obs, _, term, trunc, info = env.step(actions)
        fresh = np.array([False])
        if term[0] or trunc[0]:
            break
    metrics = {k: float(np.asarray(info[k])[0]) for k in ("success", "spl", "navigation_error", "trajectory_length") if k in info}
    doc = {"checkpoint": str(cfg.checkpoint), "split": cfg.split, "episode_id": ep.episode_id, "instruction": ep.instruction_text}
    doc.update(metrics=metrics, decisions=decisions)
    atomic_write(cfg.out / "erg.json", json.dumps(doc, indent=1) + "\n")
    tmp = cfg.out / ".erg.tmp.npz"
    np.savez_compressed(tmp, Z=np.stack(zs), beta=np.stack(betas), categories=np.array(CATEGORY_NAMES))
    tmp.replace(cfg.out / "erg.npz")
    return doc


if __name__ == "__main__":
    args = tyro.cli(ExplainConfig)
    out = explain(args)
    print(json.dumps({"out": str(args.out), "decisions": len(out["decisions"]), **out["metrics"]}))
