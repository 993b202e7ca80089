"""Evaluation with the VLN-CE metrics: ``python -m tinav.eval --agent checkpoint --checkpoint CKPT ...``.

Agents: ``checkpoint`` (a trained agent of any model in ``tinav.agent.registry``, rebuilt from
its checkpoint's config), the agents shipped with tinav (``graph-cma-r2r``, ``bg-cma-r2r``:
:mod:`tinav.agent.zoo`), ``replay`` (the split's ground-truth actions), and the baselines
``random``, ``forward`` and ``expert`` (see :mod:`tinav.agent.actors`), in BG-CMA's waypoint
action space (``--level waypoint``, candidates from a waypoint predictor: the checkpoint's or
``--predictor``) or in VLN-CE's low-level one (``--level low``).

Episodes run batched, ``--num-envs`` at a time, through the env's episode queue, so each is
played exactly once, from its start, whatever the batch size.

The output JSON holds the aggregated TL, NE, nDTW, SDTW, OSR, SR and SPL, one row per episode,
the commit, the configuration and the seed; ``python -m tinav.results`` turns a folder of them
into the README table. Every flag and the output path are checked before anything runs. If an
episode fails part-way (a bad house file, a refused episode), the episodes finished so far are
written with ``"partial": true`` and the ``"error"``, and the command exits 2 with that error.

A complete eval already at ``--out`` is never replaced by less: ``--episodes N`` below its count is refused
before any work, and a run cut off by a failing episode writes its partial document beside it, to
``NAME.partial.json``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch

from tinav import cli
from tinav.agent import actors
from tinav.agent.agents import text_features
from tinav.agent.checkpoint import load_agent, load_predictor, read_checkpoint
from tinav.agent.registry import LOW_LEVEL_ENV, WAYPOINT_ENV
from tinav.agent.text import MiniLM
from tinav.agent.zoo import SHIPPED, ShippedName, shipped_checkpoint
from tinav.data import DatasetFormatError, read_split
from tinav.envs import make_vec
from tinav.errors import InputError
from tinav.io import atomic_write, commit_id, finite_or_none, sha256_file, strict_json
from tinav.metrics import METRIC_KEYS, SHORT_NAMES, aggregate
from tinav.runtime import init_taichi


@dataclass
class EvalConfig:
    """Evaluate an agent on a split."""

    data: Path
    """Dataset folder."""
    out: Path
    """Result JSON to write (atomically); ``-`` writes no file, and prints the summary line only."""
    agent: Literal["checkpoint", "random", "forward", "expert", "replay", ShippedName] = "checkpoint"
    """Which agent (``replay``: the split's ground-truth actions, low level; a shipped agent's name: its packaged
    weights, ``python -m tinav.agent.zoo list``)."""
    checkpoint: Path | None = None
    """Trained checkpoint (``last.pt`` or ``best.pt``), for ``--agent checkpoint``."""
    level: Literal["waypoint", "low"] = "waypoint"
    """Action space of a baseline: BG-CMA's waypoints, or VLN-CE's four low-level actions."""
    predictor: Path | None = None
    """Waypoint predictor for the waypoint baselines (default: the checkpoint's)."""
    waypoint_follower: bool = False
    """Carry out each waypoint with the point-goal follower in ``tinav/VLNCE-v0``'s low-level actions (turns of
    15 degrees, 0.25 m steps, re-aimed before each), not by turning straight to it (waypoint-level agents)."""
    split: str = "val_unseen"
    """Which split."""
    episodes: Annotated[int | None, cli.at_least(1)] = None
    """Evaluate only the first N episodes."""
    num_envs: Annotated[int, cli.at_least(1)] = 8
    """Episodes run at a time."""
    name: str | None = None
    """Row name in the results table (default: the agent, or the checkpoint's run folder)."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of the random baseline."""
    forward_turns: Annotated[int, cli.at_least(0, 23)] = 0
    """15-degree right turns the low-level ``forward`` baseline takes before walking (0: along the start heading,
    which is uniform at random on tinav's splits, as VLN-CE's hand-crafted agent's random heading; 0-23 sweep it)."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi and torch threads."""
    predictions: Path | None = None
    """Also write VLN-CE's leaderboard predictions file here: per episode id, the agent's position, heading and
    stop at its start and after each step (a waypoint agent's step is one decision). The ``test`` split writes it
    by default, beside ``--out`` as ``<out>_predictions.json``."""
    tensorboard: Path | None = None
    """Also write VLN-CE's eval scalars (``eval_{split}_{metric}``, its long names) as TensorBoard events in this
    folder, at the checkpoint's epoch (0 for the other agents); needs the ``tensorboard`` extra."""
    vlnce_stats: Path | None = None
    """Also write VLN-CE's eval stats file here (``stats_ckpt_{i}_{split}.json``'s long metric names: the means
    of ``distance_to_goal``, ``success``, ``spl``, ``ndtw``, ``sdtw``, ``oracle_success``, ``path_length``,
    ``steps_taken``, with ``num_episodes``)."""


# VLN-CE's eval stats names of tinav's metrics (its measures' names, habitat-lab's nav measures).
VLNCE_NAMES = {
    "navigation_error": "distance_to_goal",
    "success": "success",
    "spl": "spl",
    "ndtw": "ndtw",
    "sdtw": "sdtw",
    "oracle_success": "oracle_success",
    "trajectory_length": "path_length",
}


def vlnce_stats(rows: list[dict]) -> dict:
    """VLN-CE's eval stats of the episode ``rows``: the mean of each measure under its long name, and ``num_episodes``."""
    summary = aggregate(rows)
    stats = {long: summary[short] for short, long in VLNCE_NAMES.items() if short in summary}
    stats["steps_taken"] = float(np.mean([r["steps"] for r in rows])) if rows else 0.0
    stats["num_episodes"] = len(rows)
    return stats


def write_tensorboard(cfg: EvalConfig, stats: dict) -> None:
    """VLN-CE's eval scalars, ``eval_{split}_{metric}``, as TensorBoard events in ``cfg.tensorboard``."""
    try:
        from torch.utils.tensorboard import SummaryWriter  # lazy: the optional tensorboard extra
    except ImportError:
        raise SystemExit("--tensorboard: needs the tensorboard package (pip install 'tinav[tensorboard]')") from None
    step = int(read_checkpoint(cfg.checkpoint)["epoch"]) if cfg.agent == "checkpoint" else 0
    with SummaryWriter(str(cfg.tensorboard)) as board:
        for key, value in stats.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
                board.add_scalar(f"eval_{cfg.split}_{key}", value, step)


def predictions_path(cfg: EvalConfig) -> Path | None:
    """Where the leaderboard predictions go: ``--predictions``, or beside ``--out`` on the test split."""
    if cfg.predictions is not None:
        return cfg.predictions
    if cfg.split == "test" and str(cfg.out) != "-":
        return cfg.out.with_name(f"{cfg.out.stem}_predictions.json")
    return None


def train_action_statistics(data: Path) -> tuple[np.ndarray, int]:
    """Action frequencies of the train split's reference actions, and its mean number of forward steps."""
    path = Path(data) / "train" / "train_gt.json.gz"
    try:
        episodes, _ = read_split(data, "train")
    except DatasetFormatError as e:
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


def make_actor(cfg: EvalConfig, episodes, progress: bool) -> tuple[object, str, dict]:
    """The actor to evaluate, the env id and the env's options."""
    if cfg.agent == "checkpoint" or cfg.agent in SHIPPED:
        if cfg.checkpoint is None and cfg.agent == "checkpoint":
            raise SystemExit("--agent checkpoint needs --checkpoint PATH")
        path = shipped_checkpoint(cfg.agent) if cfg.agent in SHIPPED else cfg.checkpoint
        agent, acfg = load_agent(path)
        if cfg.waypoint_follower and agent.spec.env_id != WAYPOINT_ENV:
            spec = agent.spec
            raise SystemExit(f"--waypoint-follower: {path} is a {spec.name} model, acting in {spec.env_id}, not {WAYPOINT_ENV}")
        feats = text_features(MiniLM(), episodes, progress)
        sizes = {"width": acfg.view_size, "height": acfg.view_size}
        return actors.PolicyActor(agent, feats), agent.spec.env_id, {**sizes, "semantic": agent.spec.semantic}
    if cfg.agent == "replay":
        return actors.ReplayActor(episodes), LOW_LEVEL_ENV, actors.ReplayActor.ENV
    if cfg.level == "waypoint":
        if cfg.predictor is None and cfg.checkpoint is not None:
            agent, acfg = load_agent(cfg.checkpoint)
            pred, size = agent.predictor, acfg.view_size
        elif cfg.predictor is None:
            raise SystemExit(f"--agent {cfg.agent} --level waypoint needs --predictor PATH (a waypoint predictor) for its candidates")
        else:
            pred, pcfg = load_predictor(cfg.predictor)
            size = int(pcfg.get("view_size", 64))
        return actors.WaypointBaseline(cfg.agent, pred, 5, cfg.seed), WAYPOINT_ENV, {"width": size, "height": size}
    freq, forward_steps = train_action_statistics(cfg.data) if cfg.agent != "expert" else (np.ones(4), 0)
    actor = actors.LowLevelBaseline(cfg.agent, freq, forward_steps, cfg.seed, cfg.forward_turns)
    return actor, LOW_LEVEL_ENV, {"width": 64, "height": 64}


def complete_episodes(path: Path) -> int | None:
    """How many episodes the complete eval at ``path`` holds; None if there is none (no file, partial, not an eval)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("partial") or not isinstance(doc.get("episodes"), list):
        return None
    return len(doc["episodes"])


def partial_path(out: Path) -> Path:
    """Where a partial document goes when ``out`` holds a complete eval: ``NAME.partial.json`` beside it."""
    out = Path(out)
    return out.with_name(f"{out.stem}.partial{out.suffix}")


def _no_file(cfg: EvalConfig) -> bool:
    return str(cfg.out) == "-"


def check(cfg: EvalConfig) -> None:
    """Check the flags, the named files and the output before any work (one-line errors)."""
    cli.check_flags(cfg)
    if not _no_file(cfg):
        cli.check_output_file(cfg.out, "--out")
    for flag, path in (("--predictions", predictions_path(cfg)), ("--vlnce-stats", cfg.vlnce_stats)):
        if path is not None:
            cli.check_output_file(path, flag)
    kept = None if _no_file(cfg) else complete_episodes(cfg.out)
    if kept is not None and cfg.episodes is not None and cfg.episodes < kept:
        raise SystemExit(
            f"--out {cfg.out}: holds a complete eval of {kept} episodes, and --episodes {cfg.episodes} would replace it "
            "with fewer (delete it first, or name another --out)"
        )
    cli.check_input_file(cfg.checkpoint, "--checkpoint")
    cli.check_input_file(cfg.predictor, "--predictor")
    if cfg.agent in SHIPPED:
        if cfg.checkpoint is not None:
            raise SystemExit(f"--checkpoint: not with --agent {cfg.agent}, which brings its own weights")
        shipped_checkpoint(cfg.agent)
    if cfg.waypoint_follower and cfg.agent in ("random", "forward", "expert") and cfg.level == "low":
        raise SystemExit("--waypoint-follower: --level low acts in VLN-CE's four actions already (waypoint-level agents only)")
    if cfg.forward_turns and (cfg.agent != "forward" or cfg.level != "low"):
        raise SystemExit(f"--forward-turns: only for --agent forward --level low, not --agent {cfg.agent} --level {cfg.level}")
    if cfg.waypoint_follower and cfg.agent == "replay":
        raise SystemExit("--waypoint-follower: --agent replay acts in VLN-CE's four actions already (waypoint-level agents only)")


def evaluate(cfg: EvalConfig, progress: bool = True, on_partial=None) -> dict:
    """Run the agent on the split and return the result document.

    Args:
        cfg: the evaluation.
        progress: show a progress bar.
        on_partial: called with the document of the episodes finished so far (``"partial": true``,
            ``"error"``) if an episode fails after at least one has finished; the error is then re-raised.
    """
    cli.check_flags(cfg)
    try:
        episodes = read_split(cfg.data, cfg.split)[0][: cfg.episodes]
    except DatasetFormatError as e:
        raise SystemExit(f"{e} (--data {cfg.data} --split {cfg.split})") from None
    if cfg.agent == "replay":
        episodes = actors.ReplayActor.playable(episodes)
        if not episodes:
            raise SystemExit(f"--agent replay: split {cfg.split!r} of {cfg.data} has no ground-truth actions ({cfg.split}_gt.json.gz)")
    torch.set_num_threads(init_taichi(cfg.threads))
    actor, env_id, env_options = make_actor(cfg, episodes, progress)
    n = max(1, min(cfg.num_envs, len(episodes)))
    follower = {"waypoint_follower": True} if cfg.waypoint_follower else {}  # the agent's level is checked where it is made
    if isinstance(actor, actors.PolicyActor):  # a trained agent's env is its model's (ModelSpec.make_env)
        env = actor.agent.spec.make_env(cfg.data, cfg.split, n, env_options["width"], **follower)
    else:
        env = make_vec(env_id, n, data=cfg.data, split=cfg.split, **env_options, **follower)
    desc = f"{cfg.agent} on {cfg.split}"
    ids = [e.episode_id for e in episodes]
    finished: dict[int, dict] = {}
    trace: dict[int, list] | None = {} if predictions_path(cfg) is not None else None
    try:
        rows = actors.rollout(env, ids, actor, seed=cfg.seed, progress=progress, desc=desc, finished=finished, trace=trace)
    except Exception as e:
        if on_partial is not None and finished:
            rows = [finished[i] for i in ids if i in finished]
            on_partial({**_document(cfg, actor, rows), "partial": True, "error": cli.one_line(e) or type(e).__name__})
        raise
    doc = _document(cfg, actor, rows)
    if trace is not None:
        doc["predictions"] = {str(i): trace[i] for i in ids}
    return doc


def _document(cfg: EvalConfig, actor, rows: list[dict]) -> dict:
    """The result document of the evaluated ``rows``."""
    summary = aggregate(rows)
    if cfg.name:
        name = cfg.name
    elif cfg.agent == "checkpoint":
        name = cfg.checkpoint.parent.name
    elif cfg.agent in SHIPPED:
        name = f"{cfg.agent} (shipped)"
    else:
        name = cfg.agent if cfg.level == "waypoint" or cfg.agent == "replay" else f"{cfg.agent} (low-level)"
    return {
        "name": name,
        "agent": cfg.agent,
        "split": cfg.split,
        "metrics": {SHORT_NAMES[m]: summary[m] for m in METRIC_KEYS if m in summary},
        "episodes": rows,
        "commit": commit_id(),
        "config": {key: (str(v) if isinstance(v, Path) else v) for key, v in asdict(cfg).items()},
        "seed": cfg.seed,
        **_training(actor),
        **_shipped(cfg),
    }


def _shipped(cfg: EvalConfig) -> dict:
    """The file and SHA-256 of a shipped agent's weights, so its numbers trace to them."""
    if cfg.agent not in SHIPPED:
        return {}
    path = shipped_checkpoint(cfg.agent)
    return {"shipped": {"name": cfg.agent, "file": str(path.relative_to(path.parents[3])), "sha256": sha256_file(path)}}


def _training(actor) -> dict:
    """The model and training seed of a checkpoint agent (for grouping seeds in the results table)."""
    if not isinstance(actor, actors.PolicyActor):
        return {}
    return {"model": actor.agent.cfg.model, "train_seed": actor.agent.cfg.seed}


def main(cfg: EvalConfig) -> dict:
    """Check everything, evaluate and write the JSON (what finished, marked partial, if an episode fails)."""
    check(cfg)

    def write(result: dict) -> None:
        if not _no_file(cfg):
            atomic_write(cfg.out, strict_json(result, indent=1) + "\n")

    beside: list[Path] = []

    def write_partial(doc: dict) -> None:  # a complete eval at --out is kept, and the partial one goes beside it
        if _no_file(cfg):
            return
        if complete_episodes(cfg.out) is None:
            return write(doc)
        beside.append(partial_path(cfg.out))
        atomic_write(beside[0], strict_json(doc, indent=1) + "\n")

    try:
        result = finite_or_none(evaluate(cfg, on_partial=write_partial))
    except InputError as e:
        if beside:
            raise InputError(f"{e} (the finished episodes are in {beside[0]}; {cfg.out} is kept)") from None
        raise
    predictions = result.pop("predictions", None)
    write(result)
    if predictions is not None:
        atomic_write(predictions_path(cfg), json.dumps(predictions) + "\n")
    if cfg.vlnce_stats is not None:
        atomic_write(cfg.vlnce_stats, strict_json(vlnce_stats(result["episodes"]), indent=1) + "\n")
    if cfg.tensorboard is not None:
        write_tensorboard(cfg, vlnce_stats(result["episodes"]))
    print(strict_json({"name": result["name"], "split": cfg.split, **result["metrics"]}))
    return result


if __name__ == "__main__":
    cli.run(main, EvalConfig)
