"""Benchmarks. Each prints JSON; speed is reported as medians and as ratios measured in one run.

Usage::

    python -m tinav.bench render --json
    python -m tinav.bench env --json
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from tinav.readme import atomic_write, replace_section


@dataclass
class Render:
    """Renderer frames/s: the 2.5D column kernel against the naive per-pixel kernel."""

    sizes: tuple[int, ...] = (256, 128)
    """Square image sizes."""
    batches: tuple[int, ...] = (1, 8, 32, 64)
    """Batch sizes (views per kernel launch)."""
    houses: int = 4
    """Distinct houses in each batch (rows cycle through them)."""
    repeats: int = 25
    """Timed calls per configuration; the median is reported."""
    naive_repeats: int = 3
    """Timed calls of the naive kernel (batch 4) per size."""
    seed: int = 0
    """Seed of the houses and poses."""
    json: bool = False
    """Print one JSON object instead of a table."""
    out: Path | None = None
    """Also write the JSON result to this file (atomically)."""
    threads: int | None = None
    """Taichi threads (default: every core)."""


@dataclass
class Env:
    """Environment steps/s: tinav's native vector envs against gymnasium's SyncVectorEnv."""

    sizes: tuple[int, ...] = (256, 128)
    """Square sensor sizes of the low-level env (rgb+depth)."""
    num_envs: tuple[int, ...] = (1, 8, 32)
    """Low-level vector env sizes."""
    waypoint_envs: int = 16
    """Waypoint env size (12-view rgb+depth panorama at ``waypoint_size``)."""
    waypoint_size: int = 128
    """Waypoint panorama view size."""
    houses: int = 4
    """Distinct houses the episodes are drawn from."""
    chunks: int = 5
    """Timed chunks per configuration; the median chunk rate is reported."""
    chunk_steps: int = 20
    """Vector steps per chunk (waypoint: decision steps)."""
    seed: int = 0
    """Seed of houses, episodes and actions."""
    json: bool = False
    """Print one JSON object instead of a table."""
    out: Path | None = None
    """Also write the JSON result to this file (atomically)."""
    threads: int | None = None
    """Taichi threads (default: every core)."""


@dataclass
class Readme:
    """Rewrite the README's benchmark section from saved benchmark JSON files."""

    inputs: tuple[Path, ...] = (Path("results/bench/render.json"), Path("results/bench/env.json"))
    """Benchmark JSON files written with --out."""
    readme: Path = Path("README.md")
    """The file whose section between the bench markers is replaced."""


COMMANDS = {"render": Render, "env": Env, "readme": Readme}


def _median_rate(fn, items: int, repeats: int) -> float:
    fn()  # warm-up (and compile)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return items / statistics.median(times)


def bench_render(cfg: Render) -> dict:
    """Measure frames/s of rgb+depth+semantic for every size and batch."""
    from tinav.render import Renderer
    from tinav.scene import generate_scene

    scenes = [generate_scene(cfg.seed + k) for k in range(cfg.houses)]
    rng = np.random.default_rng(cfg.seed)
    rows = []
    for size in cfg.sizes:
        renderer = Renderer(size, size, threads=cfg.threads)

        def poses(n):
            batch = [scenes[k % len(scenes)] for k in range(n)]
            pos = np.stack([s.sample_navigable(rng) for s in batch])
            return batch, pos, rng.uniform(-np.pi, np.pi, n)

        nb, npos, nhead = poses(4)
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
                    "naive_fps_median": round(naive_fps, 2),
                    "speedup_vs_naive": round(fps / naive_fps, 1),
                }
            )
    return {"render": rows, "machine": _machine(cfg.threads)}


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
    import gymnasium as gym
    from gymnasium.vector import SyncVectorEnv

    import tinav.envs  # noqa: F401  (registers the ids)
    from tinav.data import SceneStore
    from tinav.data.sample import random_episode
    from tinav.scene import generate_scene

    store = SceneStore()
    scenes = [generate_scene(cfg.seed + k) for k in range(cfg.houses)]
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
        native = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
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
    return {"env": rows, "machine": _machine(cfg.threads)}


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


def _machine(threads: int | None) -> dict:
    from tinav.runtime import init_taichi

    return {"cpus": os.cpu_count(), "threads": init_taichi(threads), "python": platform.python_version(), "processor": platform.machine()}


def _table(result: dict) -> str:
    """Markdown tables of a benchmark result."""
    lines = []
    for rows in result.values():
        if not isinstance(rows, list) or not rows:
            continue
        keys = list(rows[0])
        lines.append("| " + " | ".join(keys) + " |")
        lines.append("|" + "---|" * len(keys))
        for r in rows:
            lines.append("| " + " | ".join(str(r[k]) for k in keys) + " |")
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
        parts.append(f"From `{path}` ({machine.get('cpus')} CPUs, {machine.get('threads')} Taichi threads):\n")
        parts.append(_table(result))
    replace_section(cfg.readme, "bench", "\n".join(parts))


def main(cmd: Render | Env | Readme) -> dict | None:
    """Run the chosen benchmark and print its result."""
    if isinstance(cmd, Readme):
        update_readme(cmd)
        return None
    result = bench_render(cmd) if isinstance(cmd, Render) else bench_env(cmd)
    if cmd.out is not None:
        atomic_write(cmd.out, json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1) if cmd.json else _table(result))
    return result


if __name__ == "__main__":
    main(tyro.extras.subcommand_cli_from_dict(COMMANDS, description="tinav benchmarks (JSON with --json)."))
    sys.stdout.flush()
