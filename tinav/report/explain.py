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

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch

from tinav import cli
from tinav.agent.actors import PolicyActor
from tinav.agent.agents import text_features
from tinav.agent.checkpoint import load_agent
from tinav.agent.text import MiniLM, token_words, word_weights
from tinav.data import DatasetFormatError, read_split, split_path
from tinav.io import atomic_write, strict_json
from tinav.runtime import init_taichi
from tinav.scene.categories import CATEGORY_NAMES
from tinav.viz.plots import explain_figure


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
    top: Annotated[int, cli.at_least(1)] = 10
    """Object categories shown per decision."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi and torch threads."""


def waypoint_session(checkpoint: Path, data: Path, split: str, threads: int | None, what: str, need_erg: bool = True):
    """Taichi and torch threads, a waypoint agent's checkpoint (with the ERG if ``need_erg``), the split's episodes and its env.

    Returns ``(agent, agent config, episodes, make_env)``; ``make_env(n)`` builds the agent's ``n``-env vector env.

    Raises:
        SystemExit: one line naming the checkpoint (not a waypoint agent, or without the ERG) or the missing split file.
    """
    torch.set_num_threads(init_taichi(threads))
    agent, acfg = load_agent(checkpoint)
    spec = agent.spec
    if spec.level != "waypoint" or (need_erg and not spec.with_erg):
        kind = "waypoint agent with the ERG (graph-cma)" if need_erg else "waypoint agent (bg-cma, graph-cma)"
        raise SystemExit(f"{checkpoint}: a {spec.name!r} checkpoint; {what} needs a {kind}")
    try:
        episodes = read_split(data, split)[0]
    except DatasetFormatError as e:
        raise SystemExit(f"{e} (--data {data} --split {split})") from None

    def make_env(n: int):
        return spec.make_env(data, split, n, acfg.view_size, threads)

    return agent, acfg, episodes, make_env


def explain(cfg: ExplainConfig) -> dict:
    """Play the episode and write the dumps; return the JSON document."""
    agent, acfg, episodes, make_env = waypoint_session(cfg.checkpoint, cfg.data, cfg.split, cfg.threads, "explain (the ERG)")
    ep = episodes[0] if cfg.episode is None else next((e for e in episodes if e.episode_id == cfg.episode), None)
    if ep is None:
        raise SystemExit(f"{split_path(cfg.data, cfg.split)}: no episode with id {cfg.episode}")
    minilm = MiniLM()
    actor = PolicyActor(agent, text_features(minilm, [ep], False))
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
        png = cfg.out / f"decision_{len(decisions) - 1:02d}.png"
        explain_figure(png, views, chosen, list(CATEGORY_NAMES), beta_text, words, ww, cfg.top)
        obs, _, term, trunc, info = env.step(actions)
        fresh = np.array([False])
        if term[0] or trunc[0]:
            break
    metrics = {k: float(np.asarray(info[k])[0]) for k in ("success", "spl", "navigation_error", "trajectory_length") if k in info}
    doc = {"checkpoint": str(cfg.checkpoint), "split": cfg.split, "episode_id": ep.episode_id, "instruction": ep.instruction_text}
    doc.update(metrics=metrics, decisions=decisions)
    atomic_write(cfg.out / "erg.json", strict_json(doc, indent=1) + "\n")
    tmp = cfg.out / ".erg.tmp.npz"
    np.savez_compressed(tmp, Z=np.stack(zs), beta=np.stack(betas), categories=np.array(CATEGORY_NAMES))
    tmp.replace(cfg.out / "erg.npz")
    return doc


def main(cfg: ExplainConfig) -> dict:
    """Check the output folder and the checkpoint, explain the episode and print a one-line summary."""
    cli.check_output_folder(cfg.out, "--out")
    cli.check_input_file(cfg.checkpoint, "--checkpoint")
    doc = explain(cfg)
    print(strict_json({"out": str(cfg.out), "decisions": len(doc["decisions"]), **doc["metrics"]}))
    return doc


if __name__ == "__main__":
    cli.run(main, ExplainConfig)
