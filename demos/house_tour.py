"""Fly through a generated house, no agent: RGB, depth and map panels along a shortest path.

The tour walks the shortest path between two far-apart navigable points of the house
``tinav.scene.generate_scene(seed)`` (the farthest, by geodesic distance, of 64 points drawn
after the start), at the speed that fills ``--seconds``, looking ahead along the path. Frames
are composed and encoded by :mod:`tinav.viz` as ``tinav.demo``'s are (same layout, same atomic
H.264 output)::

    python demos/house_tour.py --seed 3 --out tour.mp4 --size 1280x720 --seconds 10
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from tinav import cli, demo
from tinav.viz.colors import GREEN, RED
from tinav.viz.panels import MapPanel, TextPanel, ViewPanels, compose, layout, region_size
from tinav.viz.video import VideoOutput


@dataclass
class TourConfig:
    """Render a fly-through video of a generated house (headless)."""

    seed: int = 0
    """House seed (also draws the two end points)."""
    out: Path = Path("tour.mp4")
    """The video to write: H.264 MP4, or GIF with ``--gif``."""
    size: str = "1280x720"
    """Video size ``WxH`` in pixels, both even."""
    fps: int = 10
    """Frames per second."""
    seconds: float = 10.0
    """Length of the video."""
    gif: bool = False
    """Write a GIF instead of an MP4."""
    threads: int | None = None
    """Taichi and encoder threads (default: every core)."""


def tour_path(scene, rng: np.random.Generator, candidates: int = 64) -> np.ndarray:
    """The ``(K, 3)`` shortest path from a random navigable point to the farthest of ``candidates`` others."""
    from tinav.nav import distance_field

    start = scene.sample_navigable(rng)
    ends = np.stack([scene.sample_navigable(rng) for _ in range(candidates)])
    field = distance_field(scene, start)
    d = np.asarray(field.distance(ends), np.float64)
    d[~np.isfinite(d)] = -1.0
    goal = ends[int(np.argmax(d))]
    path = field.path(goal)[::-1]  # the field's path runs from goal to start
    path = np.concatenate([start[None], path, goal[None]])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-6])
    return path[keep]


def resample(path: np.ndarray, frames: int, look_ahead: float = 0.6, smooth: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, headings and arc lengths of ``frames`` evenly spaced poses along ``path``.

    The heading looks at the point ``look_ahead`` metres further along the path (0 looks along
    -z), smoothed by a centred moving average over ``smooth`` frames.
    """
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, arc[-1], frames)

    def at(t: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, arc, path[:, k]) for k in range(3)], axis=1)

    pos = at(s)
    ahead = at(np.minimum(s + look_ahead, arc[-1])) - pos
    if len(path) >= 2:  # the last poses keep looking along the last segment
        tail = path[-1] - path[-2]
        short = np.linalg.norm(ahead[:, [0, 2]], axis=1) < 1e-3
        ahead[short] = tail
    heading = np.unwrap(np.arctan2(-ahead[:, 0], -ahead[:, 2]))
    if smooth > 1 and frames > 1:
        k = min(smooth, frames) | 1
        padded = np.pad(heading, k // 2, mode="edge")
        heading = np.convolve(padded, np.ones(k) / k, mode="valid")
    return pos, heading, s


def main(argv=None) -> dict:
    """Parse ``argv``, render the tour, print a one-line JSON summary."""
    from tinav.runtime import init_taichi
    from tinav.scene import generate_scene

    cfg = tyro.cli(TourConfig, args=None if argv is None else list(argv))
    t0 = time.perf_counter()
    size = demo.parse_size(cfg.size)
    if cfg.fps < 1 or not cfg.seconds > 0:
        raise SystemExit(f"--fps must be >= 1 and --seconds > 0, got {cfg.fps} and {cfg.seconds}")
    cli.check_output_file(cfg.out, "--out", parents=False)  # the video writer creates no folders
    init_taichi(cfg.threads)
    scene = generate_scene(cfg.seed)
    path = tour_path(scene, np.random.default_rng(cfg.seed))
    frames = max(1, int(round(cfg.seconds * cfg.fps)))
    pos, heading, arc = resample(path, frames, smooth=max(3, cfg.fps // 2))
    length = float(arc[-1])

    def room(p: np.ndarray) -> str:
        k = scene.room_at(float(p[0]), float(p[2]))
        return scene.rooms[k].type if k >= 0 else "outside"

    w, h = size
    regions = layout(w, h)
    views = ViewPanels(*region_size(regions["rgb"]), threads=cfg.threads)
    top = MapPanel(scene, *region_size(regions["map"]))
    text = TextPanel(
        *region_size(regions["text"]),
        f"{scene.scene_id} | {len(scene.rooms)} rooms | {len(scene.objects)} objects | {scene.width:.1f} x {scene.depth:.1f} m",
        f"A tour of house {cfg.seed}: from the {room(path[0])} to the {room(path[-1])} along the shortest path, {length:.1f} m.",
        h,
    )
    try:
        with VideoOutput(cfg.out, size, cfg.fps, cfg.gif, threads=cfg.threads) as video:
            for i in range(frames):
                rgb, depth = views(scene, pos[i], float(heading[i]))
                panels = {
                    "rgb": rgb,
                    "depth": depth,
                    "map": top.draw([(path, GREEN), (pos[: i + 1], RED)], [(path[-1], GREEN, 0.3)], (pos[i], heading[i])),
                    "text": text.draw(status=f"t {i / cfg.fps:.1f} s | {room(pos[i])} | {length - arc[i]:.1f} m to go"),
                }
                video.write(compose(w, h, panels, regions, {"rgb": "RGB", "depth": "depth", "map": "map"}))
    except (ValueError, OSError) as e:
        raise SystemExit(f"error: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    summary = {
        "out": str(cfg.out),
        "frames": video.frames,
        "seconds": round(video.frames / cfg.fps, 3),
        "size": f"{w}x{h}",
        "encoder": video.encoder,
        "scene": scene.scene_id,
        "path_m": round(length, 2),
        "wall_s": round(time.perf_counter() - t0, 2),
    }
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    with cli.boundary():
        main(sys.argv[1:])
