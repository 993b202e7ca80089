"""Benchmarks. Each prints JSON; speed is reported as medians and as ratios measured in one run.

Usage::

    python -m tinav.bench render --json
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np
import tyro


@dataclass
class Render:
    """Renderer frames/s: the 2.5D column kernel against the naive per-pixel kernel."""

    sizes: tuple[int, ...] = (256, 128)
    """Square image sizes."""
    batches: tuple[int, ...] = (1, 8, 32, 64)
    """Batch sizes (views per kernel launch)."""
    houses: int = 4
    """Distinct houses in each batch (rows cycle through them)."""
    repeats: int = 15
    """Timed calls per configuration; the median is reported."""
    naive_repeats: int = 3
    """Timed calls of the naive kernel (batch 4) per size."""
    seed: int = 0
    """Seed of the houses and poses."""
    json: bool = False
    """Print one JSON object instead of a table."""
    threads: int | None = None
    """Taichi threads (default: every core)."""


COMMANDS = {"render": Render}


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


def _machine(threads: int | None) -> dict:
    from tinav.runtime import init_taichi

    return {"cpus": os.cpu_count(), "threads": init_taichi(threads), "python": platform.python_version(), "processor": platform.machine()}


def _table(result: dict) -> str:
    lines = []
    for name, rows in result.items():
        if not isinstance(rows, list) or not rows:
            continue
        keys = list(rows[0])
        lines.append(f"## {name}")
        lines.append(" | ".join(keys))
        for r in rows:
            lines.append(" | ".join(str(r[k]) for k in keys))
    return "\n".join(lines)


def main(cmd: Render) -> dict:
    """Run the chosen benchmark and print its result."""
    result = bench_render(cmd)
    if cmd.json:
        print(json.dumps(result, indent=1))
    else:
        print(_table(result))
    return result


if __name__ == "__main__":
    main(tyro.extras.subcommand_cli_from_dict(COMMANDS, description="tinav benchmarks (JSON with --json)."))
    sys.stdout.flush()
