"""Evaluation with the VLN-CE metrics: ``python -m tinav.eval --agent checkpoint --checkpoint CKPT ...``.

Agents: ``checkpoint`` (a trained ``bg-cma`` or ``cma``, from its checkpoint's config), and the
baselines ``random``, ``forward`` and ``expert`` (see :mod:`tinav.agent.actors`), in BG-CMA's
waypoint action space (``--level waypoint``, candidates from a waypoint predictor: the
checkpoint's or ``--predictor``) or in VLN-CE's low-level one (``--level low``).

Episodes run batched, ``--num-envs`` at a time, through the env's episode queue, so each is
played exactly once, from its start, whatever the batch size.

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
    """Trained checkpoint (``last.pt`` or ``best.pt``), for ``--agent checkpoint``."""
    level: Literal["waypoint", "low"] = "waypoint"
    """Action space of a baseline: BG-CMA's waypoints, or VLN-CE's four low-level actions."""
    predictor: Path | None = None
    """Waypoint predictor for the waypoint baselines (default: the checkpoint's)."""
    split: str = "val_unseen"
    """Which split."""
    episodes: int | None = None
    """Evaluate only the first N episodes."""
    num_envs: int = 8
    """Episodes run at a time."""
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


def load_checkpoint(path: Path):
    """The agent and training config of a checkpoint; a one-line ``SystemExit`` if it is not one."""
    import torch

    from tinav.agent.models import WaypointPredictor
    from tinav.train import TrainConfig, make_agent

    if not Path(path).is_file():
        raise SystemExit(f"{path}: no such checkpoint file")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
        tc = {k: v for k, v in ck["config"].items() if k != "sizes"}
        tcfg = TrainConfig(**{**tc, "data": Path(tc["data"]), "out": Path(tc["out"]), "predictor": None, "rgb_init": None, "device": "cpu"})
        agent = make_agent(tcfg, WaypointPredictor())
        agent.load_state_dict(ck["agent"])
    except Exception as e:
        first = str(e).splitlines()[0] if str(e) else ""
        raise SystemExit(f"{path}: not a tinav training checkpoint ({type(e).__name__}: {first})") from None
    return agent, tcfg


def _load_predictor(path: Path | None, agent: str):
    import torch

    from tinav.agent.models import WaypointPredictor

    if path is None:
        raise SystemExit(f"--agent {agent} --level waypoint needs --predictor PATH (a waypoint predictor) for its candidates")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        pred = WaypointPredictor()
        pred.load_state_dict(state["model"])
    except Exception as e:
        raise SystemExit(f"{path}: not a waypoint predictor checkpoint ({type(e).__name__})") from None
    return pred.eval(), int(state.get("config", {}).get("view_size", 64))


def train_action_statistics(data: Path) -> tuple[np.ndarray, int]:
    """Action frequencies of the train split's reference actions, and its mean number of forward steps."""
    from tinav.data import load_split

    path = Path(data) / "train" / "train_gt.json.gz"
    try:
        episodes, _ = load_split(Path(data) / "train" / "train.json.gz")
    except Exception as e:
        raise SystemExit(f"{path}: the low-level random and forward baselines need the train split's reference actions ({e})") from None
    counts = np.zeros(4)
    forwards = []
    for e in episodes:
        if e.gt_actions:
            acts = np.asarray(e.gt_actions, dtype=np.int64)
            counts += np.bincount(acts, minlength=4)[:4]
            forwards.append(int(np.sum(acts == 1)))
    if counts.sum() == 0:
        raise SystemExit(f"{path}: no reference actions")
    return counts / counts.sum(), int(round(float(np.mean(forwards))))


def make_actor(cfg: EvalConfig, episodes, progress: bool):
    """The actor to evaluate, the env id and the view size."""
    from tinav.agent import actors

    if cfg.agent == "checkpoint":
        if cfg.checkpoint is None:
            raise SystemExit("--agent checkpoint needs --checkpoint PATH")
        agent, tcfg = load_checkpoint(cfg.checkpoint)
        from tinav.agent.text import MiniLM
        from tinav.train import _text_features

        feats = _text_features(MiniLM(), episodes, progress)
        if tcfg.model in ("bg-cma", "graph-cma"):
            return actors.WaypointPolicyActor(agent, feats, tcfg.max_candidates), "tinav/VLNCE-Waypoint-v0", tcfg.view_size
        return actors.LowLevelPolicyActor(agent, feats), "tinav/VLNCE-v0", tcfg.view_size
    if cfg.level == "waypoint":
        if cfg.predictor is None and cfg.checkpoint is not None:
            agent, tcfg = load_checkpoint(cfg.checkpoint)
            pred, size = agent.predictor, tcfg.view_size
        else:
            pred, size = _load_predictor(cfg.predictor, cfg.agent)
        return actors.WaypointBaseline(cfg.agent, pred, 5, cfg.seed), "tinav/VLNCE-Waypoint-v0", size
    freq, forward_steps = train_action_statistics(cfg.data) if cfg.agent != "expert" else (np.ones(4), 0)
    return actors.LowLevelBaseline(cfg.agent, freq, forward_steps, cfg.seed), "tinav/VLNCE-v0", 64


def evaluate(cfg: EvalConfig, progress: bool = True) -> dict:
    """Run the agent on the split and return the result document."""
    import gymnasium as gym
    import torch

    import tinav.envs  # noqa: F401
    from tinav.agent.actors import rollout
    from tinav.data import load_split
    from tinav.metrics import METRIC_KEYS, SHORT_NAMES, aggregate
    from tinav.runtime import init_taichi

    if cfg.num_envs < 1:
        raise SystemExit(f"--num-envs must be >= 1, got {cfg.num_envs}")
    split_file = cfg.data / cfg.split / f"{cfg.split}.json.gz"
    if not split_file.is_file():
        raise SystemExit(f"{split_file}: no such split file (--data {cfg.data} --split {cfg.split})")
    torch.set_num_threads(init_taichi(cfg.threads))
    episodes = load_split(split_file)[0][: cfg.episodes]
    actor, env_id, view_size = make_actor(cfg, episodes, progress)
    env = gym.make_vec(
        env_id,
        num_envs=max(1, min(cfg.num_envs, len(episodes))),
        vectorization_mode="vector_entry_point",
        data=cfg.data,
        split=cfg.split,
        width=view_size,
        height=view_size,
        semantic=hasattr(getattr(actor, "agent", None), "erg"),  # the +ERG agents detect objects in it
    )
    rows = rollout(env, [e.episode_id for e in episodes], actor, seed=cfg.seed, progress=progress, desc=f"{cfg.agent} on {cfg.split}")
    summary = aggregate(rows)
    if cfg.name:
        name = cfg.name
    elif cfg.agent == "checkpoint":
        name = cfg.checkpoint.parent.name
    else:
        name = cfg.agent if cfg.level == "waypoint" else f"{cfg.agent} (low-level)"
    return {
        "name": name,
        "agent": cfg.agent,
        "split": cfg.split,
        "metrics": {SHORT_NAMES[m]: summary[m] for m in METRIC_KEYS if m in summary},
        "episodes": rows,
        "commit": _commit(),
        "config": {key: (str(v) if isinstance(v, Path) else v) for key, v in asdict(cfg).items()},
        "seed": cfg.seed,
        **_training(actor),
    }


def _training(actor) -> dict:
    """The model and training seed of a checkpoint agent (for grouping seeds in the results table)."""
    tcfg = getattr(getattr(actor, "agent", None), "cfg", None)
    return {} if tcfg is None else {"model": tcfg.model, "train_seed": tcfg.seed}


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
