"""Evaluation with the VLN-CE metrics: ``python -m tinav.eval --agent checkpoint --checkpoint CKPT ...``.

Agents in the waypoint env (BG-CMA's action space): ``checkpoint`` (a trained BG-CMA), ``random``
(a random candidate or STOP), ``forward`` (the candidate most nearly straight ahead while one
lies within 45° of it, then STOP) and ``expert`` (BG-CMA's oracle: the upper bound). Candidates
come from a waypoint predictor (the checkpoint's, or ``--predictor``).

The output JSON holds the aggregated TL, NE, nDTW, SDTW, OSR, SR and SPL, one row per episode,
the commit, the configuration and the seed; ``python -m tinav.results`` turns a folder of them
into the README table.
"""

from __future__ import annotations

import json
import math
import subprocess
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import tyro


@dataclass
class EvalConfig:
    """Evaluate an agent on a split."""

    data: Path
    """Dataset folder."""
    out: Path
    """Result JSON to write (atomically)."""
    agent: Literal["checkpoint", "random", "forward", "expert"] = "checkpoint"
    """Which agent."""
    checkpoint: Path | None = None
    """Trained BG-CMA checkpoint (``last.pt`` or ``best.pt``), for ``--agent checkpoint``."""
    predictor: Path | None = None
    """Waypoint predictor for the baselines (default: the checkpoint's)."""
    split: str = "val_unseen"
    """Which split."""
    episodes: int | None = None
    """Evaluate only the first N episodes."""
    name: str | None = None
    """Row name in the results table (default: the agent, or the checkpoint's run folder)."""
    seed: int = 0
    """Seed of the random baseline."""
    threads: int | None = None
    """Taichi and torch threads."""


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _load(cfg: EvalConfig):
    import torch

    from tinav.agent.models import WaypointPredictor
    from tinav.train import Agent, TrainConfig

    if cfg.agent == "checkpoint":
        if cfg.checkpoint is None:
            raise SystemExit("--agent checkpoint needs --checkpoint PATH")
        try:
            ck = torch.load(cfg.checkpoint, map_location="cpu", weights_only=False)
            tc = {k: v for k, v in ck["config"].items() if k != "sizes"}
            tcfg = TrainConfig(**{**tc, "data": Path(tc["data"]), "out": Path(tc["out"]), "predictor": None})
            agent = Agent(tcfg, WaypointPredictor())
            agent.load_state_dict(ck["agent"])
        except SystemExit:
            raise
        except Exception as e:
            raise SystemExit(
                f"{cfg.checkpoint}: not a tinav training checkpoint ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
            ) from None
        return agent, tcfg.view_size, tcfg.max_candidates
    if cfg.predictor is None:
        raise SystemExit(f"--agent {cfg.agent} needs --predictor PATH (a waypoint predictor) for its candidates")
    try:
        state = torch.load(cfg.predictor, map_location="cpu", weights_only=True)
        pred = WaypointPredictor()
        pred.load_state_dict(state["model"])
    except Exception as e:
        raise SystemExit(f"{cfg.predictor}: not a waypoint predictor checkpoint ({type(e).__name__})") from None
    return pred.eval(), int(state.get("config", {}).get("view_size", 64)), 5


def evaluate(cfg: EvalConfig, progress: bool = True) -> dict:
    """Run the agent on the split and return the result document."""
    import gymnasium as gym
    import torch
    from tqdm import tqdm

    import tinav.envs  # noqa: F401
    from tinav.agent.bgcma import oracle, propose, to_env_actions
    from tinav.metrics import METRIC_KEYS, SHORT_NAMES, aggregate
    from tinav.runtime import init_taichi

    torch.set_num_threads(init_taichi(cfg.threads))
    model, view_size, k = _load(cfg)
    predictor = model.predictor if cfg.agent == "checkpoint" else model
    env = gym.make_vec(
        "tinav/VLNCE-Waypoint-v0",
        num_envs=1,
        vectorization_mode="vector_entry_point",
        data=cfg.data,
        split=cfg.split,
        width=view_size,
        height=view_size,
    )
    core = env.core
    episodes = core.source.episodes[: cfg.episodes]
    text_feats = {}
    if cfg.agent == "checkpoint":
        from tinav.agent.text import MiniLM
        from tinav.train import _text_features

        text_feats = _text_features(MiniLM(), episodes, progress)
    rng = np.random.default_rng(cfg.seed)
    rows = []
    for e in tqdm(episodes, desc=f"{cfg.agent} on {cfg.split}", disable=not progress):
        obs, info = env.reset(seed=cfg.seed, options={"episode_id": e.episode_id})
        h, prev, nd = None, torch.zeros(1), torch.zeros(1)
        steps = 0
        while True:
            cands = propose(predictor, obs["depth"], k)
            valid = np.flatnonzero(cands.mask[0])
            if cfg.agent == "checkpoint":
                from tinav.train import _batch_text

                text, tmask = _batch_text(text_feats, info["episode_id"])
                h = torch.zeros(1, model.policy.hidden) if h is None else h
                with torch.no_grad():
                    logits, h, _ = model.step(obs, cands, text, tmask, prev, h, nd)
                choice = logits.argmax(-1).numpy()
                nd = torch.ones(1)
            elif cfg.agent == "random":
                choice = np.array([int(rng.choice(np.append(valid, k)))])
            elif cfg.agent == "forward":
                off = np.abs((cands.heading[0, valid] + math.pi) % (2 * math.pi) - math.pi)
                choice = np.array([int(valid[np.argmin(off)]) if len(valid) and off.min() < math.pi / 4 else k])
            else:
                choice = oracle(core, np.array([0]), cands)
            act = int(choice[0])
            prev = torch.tensor([0.0 if act >= k else float(cands.heading[0, act])])
            obs, _, term, trunc, info = env.step(to_env_actions(cands, choice))
            steps += 1
            if term[0] or trunc[0]:
                break
        row = {"episode_id": e.episode_id, "steps": steps}
        row.update({m: float(info[m][0]) for m in METRIC_KEYS if m in info})
        rows.append(row)
    summary = aggregate(rows)
    return {
        "name": cfg.name or (cfg.checkpoint.parent.name if cfg.agent == "checkpoint" else cfg.agent),
        "agent": cfg.agent,
        "split": cfg.split,
        "metrics": {SHORT_NAMES[m]: summary[m] for m in METRIC_KEYS if m in summary},
        "episodes": rows,
        "commit": _commit(),
        "config": {key: (str(v) if isinstance(v, Path) else v) for key, v in asdict(cfg).items()},
        "seed": cfg.seed,
    }


def _clean(x):
    """NaN (a metric with no data) becomes null, so the file is strict JSON."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def main(cfg: EvalConfig) -> dict:
    """Evaluate and write the JSON."""
    from tinav.readme import atomic_write

    result = _clean(evaluate(cfg))
    atomic_write(cfg.out, json.dumps(result, indent=1, allow_nan=False) + "\n")
    print(json.dumps({"name": result["name"], "split": cfg.split, **result["metrics"]}))
    return result


if __name__ == "__main__":
    main(tyro.cli(EvalConfig))
