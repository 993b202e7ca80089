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
from tinav.render import Renderer
from tinav.scene import generate_scene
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


def main(args: Args) -> list[Path]:
    """Write RGB | depth | semantic strips and a top-down map; return the written paths."""
    cli.check_flags(args)
    cli.check_output_folder(args.out, "--out")
    scene = generate_scene(args.seed)
    renderer = Renderer(args.size, args.size, threads=args.threads)
    rng = np.random.default_rng(args.seed)
    positions = np.stack([scene.sample_navigable(rng) for _ in range(args.views)])
    headings = rng.uniform(-np.pi, np.pi, args.views)
    obs = renderer.render(scene, positions, headings)
    args.out.mkdir(parents=True, exist_ok=True)
    written = []
    for k in range(args.views):
        strip = np.concatenate([obs["rgb"][k], depth_to_rgb(obs["depth"][k]), semantic_to_rgb(obs["semantic"][k])], axis=1)
        path = args.out / f"view_{k}.png"
        cv2.imwrite(str(path), strip[:, :, ::-1])
        written.append(path)
    top = topdown_map(scene, points=[(p, (255, 60, 60), 0.15) for p in positions])
    path = args.out / "map.png"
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
