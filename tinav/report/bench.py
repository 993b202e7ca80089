"""Benchmarks. Each prints JSON; speed is reported as medians and as ratios measured in one run.

Usage::

    python -m tinav.bench render --json
    python -m tinav.bench env --json
    python -m tinav.bench train --data DATA --json
    python -m tinav.bench policy --json
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import gymnasium as gym
import numpy as np
from gymnasium.vector import SyncVectorEnv

import tinav.envs
from tinav import cli, timing
from tinav.data import SceneStore, read_split, split_path
from tinav.data.sample import random_episode, random_pose
from tinav.data.trajectories import BUILDING_OPTIONS, MULTIFLOOR_OPTIONS, make_house
from tinav.io import atomic_write, markdown_table, replace_section, strict_json
from tinav.runtime import init_taichi
from tinav.scene import generate_scene
from tinav.scene.building import level_grid


@dataclass
class Render:
    """Renderer frames/s: the 2.5D column kernel against the naive per-pixel kernel."""

    sizes: Annotated[tuple[int, ...], cli.at_least(16, 2048)] = (256, 128)
    """Square image sizes."""
    batches: Annotated[tuple[int, ...], cli.at_least(1)] = (1, 8, 32, 64)
    """Batch sizes (views per kernel launch)."""
    houses: Annotated[int, cli.at_least(1)] = 4
    """Distinct houses in each batch (rows cycle through them)."""
    house_kind: str = "v2"
    """v2: benchmark v2's buildings (the r2r preset's houses, 16-30 rooms); v1: the default 3-9 room houses; mf: the
    r2r-mf preset's buildings of 2-3 floors (no naive kernel: it renders one floor)."""
    repeats: Annotated[int, cli.at_least(1)] = 25
    """Timed calls per configuration; the median is reported."""
    naive_repeats: Annotated[int, cli.at_least(1)] = 3
    """Timed calls of the naive kernel (batch 4) per size."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of the houses and poses."""
    json: bool = False
    """Print one JSON object instead of a table."""
    out: Path | None = None
    """Also write the JSON result to this file (atomically)."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi threads (default: every core)."""


@dataclass
class Env:
    """Environment steps/s: tinav's native vector envs against gymnasium's SyncVectorEnv."""

    sizes: Annotated[tuple[int, ...], cli.at_least(16, 2048)] = (256, 128)
    """Square sensor sizes of the low-level env (rgb+depth)."""
    num_envs: Annotated[tuple[int, ...], cli.at_least(1)] = (1, 8, 32)
    """Low-level vector env sizes."""
    waypoint_envs: Annotated[int, cli.at_least(1)] = 16
    """Waypoint env size (12-view rgb+depth panorama at ``waypoint_size``)."""
    waypoint_size: Annotated[int, cli.at_least(16, 2048)] = 128
    """Waypoint panorama view size."""
    houses: Annotated[int, cli.at_least(1)] = 4
    """Distinct houses the episodes are drawn from."""
    house_kind: str = "v2"
    """v2: benchmark v2's buildings (the r2r preset's houses, 16-30 rooms); v1: the default 3-9 room houses; mf: the
    r2r-mf preset's buildings of 2-3 floors (no naive kernel: it renders one floor)."""
    chunks: Annotated[int, cli.at_least(1)] = 5
    """Timed chunks per configuration; the median chunk rate is reported."""
    chunk_steps: Annotated[int, cli.at_least(1)] = 20
    """Vector steps per chunk (waypoint: decision steps)."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of houses, episodes and actions."""
    json: bool = False
    """Print one JSON object instead of a table."""
    out: Path | None = None
    """Also write the JSON result to this file (atomically)."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi threads (default: every core)."""


@dataclass
class Train:
    """Training speed of each model, and one default-preset epoch's wall time.

    The rate is agent decision steps/s of the online imitation loop (forward, oracle, env step,
    backward every ``chunk`` steps), next to env-only steps/s with the same sizes in the same run.
    For the low-level models it adds the feature store's frames/s: collecting teacher-forced frames
    with all envs batched (``store_collect_frames_per_s``), and training over them
    (``store_train_frames_per_s``, the ``default`` preset's lanes).
    """

    data: Path = Path("DATA")
    """Dataset folder (its train and val_unseen splits)."""
    models: tuple[str, ...] = ("bg-cma", "cma")
    """Models to measure."""
    predictor: Path | None = None
    """Waypoint predictor (default: an untrained one; speed does not depend on its weights)."""
    chunks: Annotated[int, cli.at_least(1)] = 5
    """Timed chunks per model; the median rate is reported."""
    chunk_steps: Annotated[int, cli.at_least(1)] = 20
    """Training steps per chunk."""
    epoch: bool = True
    """Also time one whole epoch of the default preset."""
    profile: bool = False
    """Also split a decision's time into its parts (``tinav.timing`` sections): the env (render, move, episode start),
    the RGB and depth encoders, the instruction encoder, the waypoint predictor and NMS, the detector and ERG, the policy forward,
    the oracle, L_G, backward, the optimizer, and the rest (Python glue)."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of the training run."""
    json: bool = False
    """Print one JSON object instead of a table."""
    out: Path | None = None
    """Also write the JSON result to this file (atomically)."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi and torch threads (default: every core)."""


@dataclass
class Policy:
    """The waypoint policies' forward and backward over a rollout, with each form of the attention scores.

    The scores taken through the key projection (:func:`tinav.agent.policy.scores_through`) against projecting
    every key first (the naive form). The two forms alternate, ``repeats`` times each, in one process on random
    inputs of the default presets' sizes; the medians and their ratio are reported, with the largest difference
    between the two forms' logits.
    """

    models: tuple[Literal["bg-cma", "graph-cma"], ...] = ("bg-cma", "graph-cma")
    """Policies to measure (bg-cma: BG-CMA's; graph-cma: with the ERG's object rows)."""
    rows: Annotated[int, cli.at_least(1)] = 16
    """Batch rows (the envs of a training step)."""
    steps: Annotated[int, cli.at_least(1)] = 20
    """Decisions per rollout; backward runs once through all of them, as in training."""
    objects: Annotated[int, cli.at_least(1)] = 100
    """ERG object rows per step (graph-cma)."""
    repeats: Annotated[int, cli.at_least(1)] = 15
    """Timed rollouts per form; the medians are reported."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of the weights and inputs."""
    json: bool = False
    """Print one JSON object instead of a table."""
    out: Path | None = None
    """Also write the JSON result to this file (atomically)."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi and torch threads (default: every core)."""


@dataclass
class Readme:
    """Rewrite the README's benchmark section from saved benchmark JSON files."""

    inputs: tuple[Path, ...] = (
        Path("results/bench/render.json"),
        Path("results/bench/env.json"),
        Path("results/bench/train.json"),
        Path("results/bench/train_profile_before.json"),
        Path("results/bench/train_profile.json"),
        Path("results/bench/back_to_back/train_bg-cma_before.json"),
        Path("results/bench/back_to_back/train_bg-cma_after.json"),
        Path("results/bench/back_to_back/train_graph-cma_before.json"),
        Path("results/bench/back_to_back/train_graph-cma_after.json"),
    )
    """Benchmark JSON files written with --out."""
    readme: Path = Path("docs/benchmarks.md")
    """The file whose section between the bench markers is replaced."""


COMMANDS = {"render": Render, "env": Env, "train": Train, "policy": Policy, "readme": Readme}


def _median_rate(fn, items: int, repeats: int) -> float:
    fn()  # warm-up (and compile)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return items / statistics.median(times)


def _houses(kind: str, seed: int, n: int) -> list:
    """The benchmark's houses: ``n`` of benchmark ``kind`` (v1, v2 or mf) from ``seed`` on."""
    if kind not in ("v1", "v2", "mf"):
        raise SystemExit(f"--house-kind: expected v1, v2 or mf, got {kind!r}")
    if kind == "mf":
        return [make_house(seed + k, MULTIFLOOR_OPTIONS) for k in range(n)]
    options = BUILDING_OPTIONS if kind == "v2" else {}
    return [generate_scene(seed + k, **options) for k in range(n)]


def _free_m2(scene) -> float:
    if scene.multifloor:
        grids = [level_grid(scene, k) for k in range(len(scene.levels))]
        return float(sum(g.free.sum() * g.resolution**2 for g in grids))
    return float(scene.navigability().free.sum()) * scene.navigability().resolution ** 2


def _house_info(kind: str, scenes: list) -> dict:
    free = [_free_m2(s) for s in scenes]
    rooms = float(np.mean([len(s.rooms) for s in scenes]))
    return {"kind": kind, "count": len(scenes), "rooms_mean": rooms, "free_m2_mean": round(float(np.mean(free)), 1)}


def bench_render(cfg: Render) -> dict:
    """Measure frames/s of rgb+depth+semantic for every size and batch."""
    from tinav.render import Renderer  # lazy: pulls taichi

    scenes = _houses(cfg.house_kind, cfg.seed, cfg.houses)
    rng = np.random.default_rng(cfg.seed)
    rows = []
    for size in cfg.sizes:
        renderer = Renderer(size, size, threads=cfg.threads)

        def poses(n):
            batch = [scenes[k % len(scenes)] for k in range(n)]
            pos = np.stack([random_pose(s, rng) for s in batch])
            return batch, pos, rng.uniform(-np.pi, np.pi, n)

        nb, npos, nhead = poses(4)
        naive_fps = None  # the naive kernel renders houses of one floor only
        if cfg.house_kind != "mf":
            naive_fps = _median_rate(lambda r=renderer, b=nb, p=npos, h=nhead: r.render_naive(b, p, h), 4, cfg.naive_repeats)
        for batch in cfg.batches:
            b, pos, head = poses(batch)
            out = renderer.render(b, pos, head)
            fps = _median_rate(lambda r=renderer, b=b, p=pos, h=head, o=out: r.render(b, p, h, out=o), batch, cfg.repeats)
            rows.append(
                {
                    "width": size,
                    "height": size,
                    "batch": batch,
                    "sensors": "rgb+depth+semantic",
                    "fps_median": round(fps, 1),
                    "naive_fps_median": None if naive_fps is None else round(naive_fps, 2),
                    "speedup_vs_naive": None if naive_fps is None else round(fps / naive_fps, 1),
                }
            )
    return {"render": rows, "machine": _machine(cfg.threads), "houses": _house_info(cfg.house_kind, scenes)}


def _chunk_rate(step, items_per_step: int, chunks: int, steps: int) -> float:
    for _ in range(3):
        step()  # warm-up (and compile)
    rates = []
    for _ in range(chunks):
        t = time.perf_counter()
        for _ in range(steps):
            step()
        rates.append(items_per_step * steps / (time.perf_counter() - t))
    return statistics.median(rates)


def bench_env(cfg: Env) -> dict:
    """Measure agent steps/s of the native vector envs and of SyncVectorEnv, in one run."""
    store = SceneStore()
    scenes = _houses(cfg.house_kind, cfg.seed, cfg.houses)
    for sc in scenes:
        store.add(sc)
    rng = np.random.default_rng(cfg.seed)
    episodes = [random_episode(scenes[k % len(scenes)], rng, k) for k in range(4 * cfg.houses)]

    def low_level_actions(n):
        return rng.integers(1, 4, n)  # FORWARD / LEFT / RIGHT: episodes run to the step limit

    def waypoint_actions(n):
        return {
            "stop": np.zeros(n, np.int64),
            "heading": rng.uniform(-np.pi, np.pi, n).astype(np.float32),
            "distance": rng.uniform(0.25, 3.0, n).astype(np.float32),
        }

    def measure(env_id, n, size, actions):
        kw = dict(episodes=episodes, scenes=store, width=size, height=size, threads=cfg.threads)
        native = tinav.envs.make_vec(env_id, n, **kw)
        sync = SyncVectorEnv([lambda: gym.make(env_id, **kw) for _ in range(n)])
        rates = []
        for env in (native, sync):
            env.reset(seed=cfg.seed)
            rates.append(_chunk_rate(lambda e=env: e.step(actions(n)), n, cfg.chunks, cfg.chunk_steps))
        return rates

    rows = []
    for size in cfg.sizes:
        for n in cfg.num_envs:
            nat, syn = measure("tinav/VLNCE-v0", n, size, low_level_actions)
            rows.append(_env_row("tinav/VLNCE-v0", n, size, "rgb+depth", nat, syn))
    nat, syn = measure("tinav/VLNCE-Waypoint-v0", cfg.waypoint_envs, cfg.waypoint_size, waypoint_actions)
    rows.append(_env_row("tinav/VLNCE-Waypoint-v0", cfg.waypoint_envs, cfg.waypoint_size, "12-view rgb+depth", nat, syn))
    return {"env": rows, "machine": _machine(cfg.threads), "houses": _house_info(cfg.house_kind, scenes)}


def _env_row(env_id, n, size, sensors, native, sync) -> dict:
    return {
        "env": env_id,
        "num_envs": n,
        "width": size,
        "height": size,
        "sensors": sensors,
        "steps_per_s_median": round(native, 1),
        "sync_vector_env_steps_per_s_median": round(sync, 1),
        "speedup_vs_sync": round(native / sync, 2),
    }


def bench_train(cfg: Train) -> dict:
    """Measure training steps/s of each model and one default epoch's wall time, in one run.

    For the low-level models it adds the feature store's collection and training frames/s.
    """
    import dataclasses
    import itertools

    import torch  # lazy: the render and env benches do not need it

    from tinav.agent.agents import text_features  # lazy: pulls torch
    from tinav.agent.checkpoint import load_predictor  # lazy: pulls torch
    from tinav.agent.encoders import WaypointPredictor  # lazy: pulls torch
    from tinav.agent.registry import Preset, model_spec  # lazy: pulls torch
    from tinav.agent.text import MiniLM  # lazy: pulls torch and transformers
    from tinav.training.config import TrainConfig  # lazy: pulls torch
    from tinav.training.loop import evaluate, make_optimizer, run_epoch  # lazy: pulls torch

    machine = _machine(cfg.threads)
    torch.set_num_threads(machine["threads"])
    if not split_path(cfg.data, "train").is_file():
        raise SystemExit(f"{cfg.data}: no train split (python -m tinav.data generate --out {cfg.data})")
    minilm = MiniLM()
    train_eps, _ = read_split(cfg.data, "train")
    val_eps, _ = read_split(cfg.data, "val_unseen")
    rows, profile = [], []
    for model in cfg.models:
        spec = model_spec(model)
        tc = TrainConfig(data=cfg.data, out=Path(os.devnull), model=model, preset="default", seed=cfg.seed, threads=cfg.threads)
        default = spec.presets["default"]
        predictor = WaypointPredictor() if cfg.predictor is None else load_predictor(cfg.predictor)[0]
        torch.manual_seed(cfg.seed)
        agent = spec.build(tc.agent_config(), predictor)
        opt = make_optimizer(tc, agent.params)
        feats = text_features(minilm, train_eps, progress=False)
        n = default.num_envs
        env = spec.make_env(tc.data, "train", n, tc.view_size, tc.threads)

        chunk_seeds = itertools.count(cfg.seed)

        def train_chunk(tc=tc, agent=agent, opt=opt, env=env, feats=feats, n=n, seeds=chunk_seeds):
            # Every chunk starts new episodes, as training does: the same ones again would find
            # their goals' distance fields in the cache and leave the episode starts' cost out.
            short = dataclasses.replace(tc, seed=next(seeds))
            short.sizes = Preset(1, cfg.chunk_steps, n, 0)
            short.preset = "quick"  # no progress bar
            run_epoch(short, agent, opt, env, feats, 0)

        train_rate = _median_rate(train_chunk, cfg.chunk_steps * n, cfg.chunks)
        if cfg.profile:
            with timing.record() as parts:
                for _ in range(cfg.chunks):
                    train_chunk()
            profile.extend(_profile_rows(model, parts, cfg.chunks * cfg.chunk_steps * n))
        if spec.level == "waypoint":  # turn 0.5 rad, then up to 1 m forward
            act = {"stop": np.zeros(n, np.int64), "heading": np.full(n, 0.5, np.float32), "distance": np.full(n, 1.0, np.float32)}
        else:
            act = np.ones(n, dtype=np.int64)
        env.reset(seed=cfg.seed)
        env_rate = _chunk_rate(lambda env=env, act=act: env.step(act), n, cfg.chunks, cfg.chunk_steps)
        row = {
            "model": model,
            "num_envs": n,
            "view": tc.view_size,
            "train_steps_per_s": round(train_rate, 1),
            "env_steps_per_s": round(env_rate, 1),
            "sim_share": round(train_rate / env_rate, 3),
        }
        if spec.store_presets is not None:
            row.update(_bench_store(tc, agent, opt, env, train_eps, minilm, cfg, profile if cfg.profile else None))
        if cfg.epoch:
            val_feats = text_features(minilm, val_eps[: default.eval_episodes], progress=False)
            full = dataclasses.replace(tc)
            full.sizes, full.preset = default, "quick"
            t = time.perf_counter()
            run_epoch(full, agent, opt, env, feats, 0)
            row["epoch_train_s"] = round(time.perf_counter() - t, 1)
            t = time.perf_counter()
            evaluate(full, agent, "val_unseen", default.eval_episodes, val_feats)
            row["epoch_eval_s"] = round(time.perf_counter() - t, 1)
            row["default_epochs"] = default.epochs
            row["steps_per_epoch"] = default.steps_per_epoch
        rows.append(row)
    out = {"train": rows, "machine": machine, "data": str(cfg.data), "predictor": str(cfg.predictor or "untrained")}
    if cfg.profile:
        out["profile"] = profile
    return out


def bench_policy(cfg: Policy) -> dict:
    """Median seconds of a rollout's forward and backward with each form of the attention scores, in one run."""
    import contextlib

    import torch  # lazy: the render and env benches do not need it

    from tinav.agent import policy as policy_module  # lazy: pulls torch
    from tinav.agent.registry import model_spec  # lazy: pulls torch

    def projected(query, linear, keys):  # the naive form: every key through the projection
        return torch.einsum("bh,bkh->bk", query, linear(keys))

    @contextlib.contextmanager
    def scores(form):
        kept = policy_module.scores_through
        policy_module.scores_through = form
        try:
            yield
        finally:
            policy_module.scores_through = kept

    machine = _machine(cfg.threads)
    torch.set_num_threads(machine["threads"])
    rows = []
    for model in cfg.models:
        erg = model_spec(model).with_erg
        torch.manual_seed(cfg.seed)
        net = policy_module.GraphCMA() if erg else policy_module.WaypointCMA()
        b, k, m = cfg.rows, 12, 80
        g = torch.Generator().manual_seed(cfg.seed)
        text = torch.randn(b, m, net.text.out_dim, generator=g)
        text_mask = torch.ones(b, m, dtype=torch.bool)
        cand = torch.randn(cfg.steps, b, k, net.hidden, generator=g)
        cand_mask = torch.rand(cfg.steps, b, k, generator=g) < 0.6
        objects = torch.randn(cfg.steps, b, cfg.objects, 384, generator=g) if erg else None
        heading = torch.randn(cfg.steps, b, generator=g)

        def rollout(net=net, text=text, text_mask=text_mask, cand=cand, cand_mask=cand_mask, objects=objects, heading=heading):
            n = text.shape[0]
            h, ones, total, logits = torch.zeros(n, net.hidden), torch.ones(n), 0.0, []
            for t in range(cfg.steps):
                extra = () if objects is None else (objects[t],)
                out, h, _ = net(text, text_mask, cand[t], cand_mask[t], heading[t], h, ones, *extra)
                logits.append(out.detach())
                total = total + out.masked_fill(out.isinf(), 0).sum()
            net.zero_grad(set_to_none=True)
            total.backward()
            return torch.stack(logits)

        with scores(projected):
            naive_logits = rollout()
        fast_logits = rollout()
        finite = naive_logits.isfinite()
        times = {"through": [], "projected": []}
        for _ in range(cfg.repeats):
            for form in ("projected", "through"):
                with scores(projected) if form == "projected" else contextlib.nullcontext():
                    t = time.perf_counter()
                    rollout()
                    times[form].append(time.perf_counter() - t)
        through, naive = statistics.median(times["through"]), statistics.median(times["projected"])
        rows.append(
            {
                "model": model,
                "rows": b,
                "steps": cfg.steps,
                "objects": cfg.objects if erg else 0,
                "projected_ms": round(1e3 * naive, 2),
                "through_ms": round(1e3 * through, 2),
                "speedup": round(naive / through, 2),
                "max_logit_diff": float((naive_logits[finite] - fast_logits[finite]).abs().max()),
            }
        )
    return {"policy": rows, "machine": machine}


def _bench_store(tc, agent, opt, env, train_eps, minilm, cfg: Train, profile: list | None = None) -> dict:
    """A low-level model's feature-store loop: frames/s of collection and of training over the frames.

    The collection is teacher-forced with all envs batched; the training runs the ``default`` preset's
    lanes over what was collected. Both are medians over ``cfg.chunks``. With ``profile``, one more
    epoch over the frames is split into its sections, appended as rows of model ``"MODEL (store)"``.
    """
    import dataclasses
    import tempfile

    from tinav.agent.store import FeatureStore, InstructionTable, collect, store_meta  # lazy: pulls torch
    from tinav.training.loop import store_epoch  # lazy: pulls torch

    # 8 episodes a row per chunk: the tail of a collection (rows idle once the queue is used up) stays a small share,
    # as in a run's collection of thousands of episodes, and the store holds enough episodes for the lanes.
    n = env.num_envs
    per = 8 * n
    per_chunk = [train_eps[(c * per + k) % len(train_eps)] for c in range(cfg.chunks) for k in range(per)]
    table = InstructionTable(minilm)
    tokens = {e.episode_id: minilm.token_ids(e.instruction_text) for e in per_chunk}
    feats = table.add(list(tokens), list(tokens.values()))
    collect_rates, train_rates = [], []
    with tempfile.TemporaryDirectory() as tmp:
        meta = store_meta(
            agent, split_path(tc.data, "train"), tc.view_size, tc.store_dtype, tc.store_sizes.p, cfg.predictor, None, tc.detector, tc.seed
        )
        store = FeatureStore(Path(tmp) / "store", meta)
        for c in range(cfg.chunks):
            eps = list({e.episode_id: e for e in per_chunk[c * per : (c + 1) * per]}.values())
            t = time.perf_counter()
            added = collect(agent, env, eps, store, c, 1.0, tokens, feats, seed=cfg.seed, progress=False)
            collect_rates.append(added / (time.perf_counter() - t))
        data = store.load()
        quiet = dataclasses.replace(tc, preset="quick")  # no progress bar
        quiet.sizes, quiet.store_sizes = tc.sizes, tc.store_sizes
        for c in range(cfg.chunks):
            t = time.perf_counter()
            store_epoch(quiet, agent, opt, data, feats, c)
            train_rates.append(data.frames / (time.perf_counter() - t))
        if profile is not None:
            with timing.record() as parts:
                store_epoch(quiet, agent, opt, data, feats, cfg.chunks)
            profile.extend(_profile_rows(f"{tc.model} (store)", parts, data.frames))
    return {
        "store_collect_frames_per_s": round(float(np.median(collect_rates)), 1),
        "store_train_frames_per_s": round(float(np.median(train_rates)), 1),
        "store_lanes": tc.store_sizes.lanes,
        "store_frames": data.frames,
    }


def _profile_rows(model: str, parts: dict[str, float], decisions: int) -> list[dict]:
    """One row per section: its milliseconds per decision and its share of the loop; the rest is Python glue."""
    total = parts.pop("total")
    parts["other (python, glue)"] = total - sum(parts.values())
    rows = [
        {"model": model, "part": k, "ms_per_decision": round(1000 * v / decisions, 2), "share": round(v / total, 3)}
        for k, v in sorted(parts.items(), key=lambda kv: -kv[1])
    ]
    rows.append({"model": model, "part": "total", "ms_per_decision": round(1000 * total / decisions, 2), "share": 1.0})
    return rows


def _machine(threads: int | None) -> dict:
    return {"cpus": os.cpu_count(), "threads": init_taichi(threads), "python": platform.python_version(), "processor": platform.machine()}


def _table(result: dict) -> str:
    """Markdown tables of a benchmark result."""
    lines = []
    for rows in result.values():
        if not isinstance(rows, list) or not rows:
            continue
        keys = list(rows[0])
        lines += markdown_table(keys, ([r[k] for k in keys] for r in rows))
        lines.append("")
    return "\n".join(lines)


def update_readme(cfg: Readme) -> None:
    """Replace the README text between the bench markers with tables of the JSON files."""
    parts = []
    for path in cfg.inputs:
        try:
            result = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise SystemExit(f"{path}: cannot read benchmark JSON ({e})") from None
        machine = result.get("machine", {})
        h = result.get("houses")
        where = ""
        if h:
            where = f"; {h['count']} {h['kind']} houses, {h['rooms_mean']:.1f} rooms and {h['free_m2_mean']:.0f} m² free floor on average"
        parts.append(f"From `{path}` ({machine.get('cpus')} CPUs, {machine.get('threads')} Taichi threads{where}):\n")
        parts.append(_table(result))
    replace_section(cfg.readme, "bench", "\n".join(parts))


def main(cmd: Render | Env | Train | Policy | Readme) -> dict | None:
    """Run the chosen benchmark and print its result (its flags and output file are checked first)."""
    cli.check_flags(cmd)
    if isinstance(cmd, Readme):
        update_readme(cmd)
        return None
    if cmd.out is not None:
        cli.check_output_file(cmd.out, "--out")
    if isinstance(cmd, Train):
        cli.check_input_file(cmd.predictor, "--predictor")
    result = {Render: bench_render, Env: bench_env, Train: bench_train, Policy: bench_policy}[type(cmd)](cmd)
    if cmd.out is not None:
        atomic_write(cmd.out, strict_json(result, indent=1) + "\n")
    print(strict_json(result, indent=1) if cmd.json else _table(result))
    return result


if __name__ == "__main__":
    cli.run(main, COMMANDS, description="tinav benchmarks (JSON with --json).")
