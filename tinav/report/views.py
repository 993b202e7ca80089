"""Render a few views of a generated house to PNG files.

Usage::

    python -m tinav.views --seed 0 --out out/views
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import cv2
import numpy as np

from tinav import cli
from tinav.data.sample import random_pose
from tinav.data.trajectories import MULTIFLOOR_OPTIONS
from tinav.nav.floors import locate
from tinav.render import Renderer
from tinav.scene import generate_building, generate_scene
from tinav.viz.colors import depth_to_rgb, semantic_to_rgb
from tinav.viz.topdown import topdown_map


@dataclass
class Args:
    """Render views of a procedurally generated house."""

    out: Path = Path("out/views")
    """Folder for the PNG files."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """House seed."""
    views: Annotated[int, cli.at_least(1)] = 4
    """How many random poses to render."""
    size: Annotated[int, cli.at_least(16, 2048)] = 256
    """Image width and height in pixels."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi threads (default: every core)."""
    images_only: bool = False
    """Write only the PNG images (no house file or mesh)."""
    floors: Annotated[int, cli.at_least(1, 3)] = 1
    """1: a house of one floor; 2 or 3: a building of that many floors joined by stairs (the r2r-mf preset's), with a
    fifth of the views on the stairs and a top-down map of every floor (map_floor_K.png)."""


def main(args: Args) -> list[Path]:
    """Write RGB | depth | semantic strips and a top-down map; return the written paths."""
    cli.check_flags(args)
    cli.check_output_folder(args.out, "--out")
    if args.floors > 1:
        options = {k: v for k, v in MULTIFLOOR_OPTIONS.items() if k != "multifloor"}
        scene = generate_building(args.seed, floors=args.floors, **options)
    else:
        scene = generate_scene(args.seed)
    renderer = Renderer(args.size, args.size, threads=args.threads)
    rng = np.random.default_rng(args.seed)
    positions = np.stack([random_pose(scene, rng) for _ in range(args.views)])
    headings = rng.uniform(-np.pi, np.pi, args.views)
    obs = renderer.render(scene, positions, headings)
    args.out.mkdir(parents=True, exist_ok=True)
    written = []
    for k in range(args.views):
        strip = np.concatenate([obs["rgb"][k], depth_to_rgb(obs["depth"][k]), semantic_to_rgb(obs["semantic"][k])], axis=1)
        path = args.out / f"view_{k}.png"
        cv2.imwrite(str(path), strip[:, :, ::-1])
        written.append(path)
    for level in range(len(scene.levels)) if scene.multifloor else [None]:
        shown = [p for p in positions if level is None or locate(scene, p) == ("floor", level)]
        top = topdown_map(scene, points=[(p, (255, 60, 60), 0.15) for p in shown], level=level)
        path = args.out / ("map.png" if level is None else f"map_floor_{level}.png")
        cv2.imwrite(str(path), top[:, :, ::-1])
        written.append(path)
    if not args.images_only:
        scene.save(args.out / f"{scene.scene_id}.scene.json.gz")
        scene.export_mesh(args.out / f"{scene.scene_id}.glb")
    return written


def _cli(args: Args) -> list[Path]:
    paths = main(args)
    print(f"wrote {len(paths)} images to {paths[0].parent}/:", ", ".join(p.name for p in paths), file=sys.stderr)
    print(paths[0].parent)
    return paths


if __name__ == "__main__":
    cli.run(_cli, Args)
