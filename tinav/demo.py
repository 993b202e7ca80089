"""Headless demo videos of an agent following an instruction: ``python -m tinav.demo``.

One episode of a split is played by an agent (the shortest-path ``expert``, VLN-CE's ``random``
baseline, or a trained ``checkpoint``) and every frame of its motion is rendered to an H.264 MP4
(or a GIF with ``--gif``), with no display::

    python -m tinav.demo --data DATA --split val_unseen --agent checkpoint --checkpoint runs/demo/last.pt --out demo.mp4

A frame holds four panels (see :func:`layout`): the egocentric RGB view and the colour-mapped
depth, rendered at the panel size for the frame's pose (the agent itself observes at its own,
smaller size); a top-down map with the room names, the reference path (green), the goal radius,
the trajectory so far (red), the agent's arrow and, for waypoint agents, the candidate waypoints
of the current decision (the chosen one highlighted); and a text panel with the instruction
(its words shaded by the agent's text attention, where it has one), the step counter and the
distance to goal, and, held for a second at the end, the episode's metrics. A Graph-CMA agent
(``actor.last["erg"]``) adds a strip of its most attended object categories.

The motion is smooth: a waypoint decision's turn is interpolated at most 15° per frame, then
every 0.25 m forward step of the move is one frame; a low-level step is one frame. The same
arguments give the same frames. The output is written to a temporary file next to it and renamed
when complete, so a failed run never leaves a half-written video.

The panel, composition and encoding helpers (:class:`ViewPanels`, :class:`MapPanel`,
:class:`TextPanel`, :func:`compose`, :class:`VideoOutput`) are reused by ``demos/house_tour.py``.
"""

from __future__ import annotations

import bisect
import contextlib
import json
import math
import os
import re
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import tyro

Region = tuple[int, int, int, int]

BACKGROUND = (16, 17, 22)
PANEL = (30, 32, 40)
GREEN = (60, 200, 60)
RED = (230, 60, 60)
CANDIDATE = (80, 200, 255)
CHOSEN = (255, 210, 40)
TURN_STEP = math.radians(15.0)  # at most this much turn per frame
UNIFORM_FREQ = (0.05, 0.65, 0.15, 0.15)  # random agent's action frequencies without a train split
FONT = cv2.FONT_HERSHEY_SIMPLEX
MIN_SIZE = (128, 72)


@dataclass
class DemoConfig:
    """Render a video of an agent following one instruction (headless)."""

    data: Path
    """Dataset folder (``python -m tinav.data generate``)."""
    split: str = "val_unseen"
    """Which split."""
    episode: int | None = None
    """Episode id (default: the split's first episode)."""
    agent: Literal["expert", "random", "checkpoint"] = "expert"
    """Who acts: the shortest-path follower, VLN-CE's random baseline, or a trained checkpoint."""
    checkpoint: Path | None = None
    """Trained checkpoint (``last.pt`` or ``best.pt``), for ``--agent checkpoint``."""
    out: Path = Path("demo.mp4")
    """The video to write: H.264 MP4, or GIF with ``--gif`` (the suffix is not looked at)."""
    fps: int = 10
    """Frames per second."""
    size: str = "1280x720"
    """Video size ``WxH`` in pixels, both even."""
    gif: bool = False
    """Write a GIF instead of an MP4."""
    png_every: int | None = None
    """Also write every N-th frame as a PNG into ``<out stem>_frames/``."""
    max_frames: int | None = None
    """Stop after this many frames."""
    seed: int = 0
    """Seed of the env reset and of the random agent."""
    threads: int | None = None
    """Taichi, torch and encoder threads (default: every core)."""


# ---------------------------------------------------------------------------------------------
# Arguments and output checks
# ---------------------------------------------------------------------------------------------
def parse_size(size: str) -> tuple[int, int]:
    """``"WxH"`` as ``(W, H)``; a one-line ``SystemExit`` unless both are even and large enough."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(size))
    if m is None:
        raise SystemExit(f"--size {size!r}: expected WxH, e.g. 1280x720")
    w, h = int(m.group(1)), int(m.group(2))
    if w % 2 or h % 2:
        raise SystemExit(f"--size {size}: width and height must both be even (H.264 with yuv420p)")
    if w < MIN_SIZE[0] or h < MIN_SIZE[1]:
        raise SystemExit(f"--size {size}: at least {MIN_SIZE[0]}x{MIN_SIZE[1]}")
    return w, h


def check_output(out: Path) -> None:
    """A one-line ``SystemExit`` unless ``out`` can be written (checked before anything is rendered)."""
    out = Path(out)
    parent = out.parent if str(out.parent) else Path(".")
    if out.is_dir():
        raise SystemExit(f"{out}: is a folder, not an output file")
    if not parent.is_dir():
        raise SystemExit(f"{out}: cannot write the output, its folder {parent} does not exist")
    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=f".{out.name}.", suffix=".probe"):
            pass
    except OSError as e:
        raise SystemExit(f"{out}: cannot write the output, its folder {parent} is not writable ({e.strerror})") from None


# ---------------------------------------------------------------------------------------------
# Layout and panels
# ---------------------------------------------------------------------------------------------
def layout(width: int, height: int, erg: bool = False) -> dict[str, Region]:
    """The panel regions of a ``width x height`` frame, as ``(x0, y0, x1, y1)`` (end exclusive).

    The left half holds the RGB view over the depth view (same size); the right half the map
    over the text panel. With ``erg`` the text panel gives its lower part to an ``"erg"`` strip.
    """
    g = max(2, 2 * round(min(width, height) / 360))
    xm = width // 2
    vh = (height - 3 * g) // 2
    regions = {
        "rgb": (g, g, xm - g // 2, g + vh),
        "depth": (g, 2 * g + vh, xm - g // 2, 2 * g + 2 * vh),
    }
    rx0, rx1 = xm + g // 2, width - g
    mh = int(round((height - 3 * g) * 0.6))
    regions["map"] = (rx0, g, rx1, g + mh)
    ty0, ty1 = 2 * g + mh, height - g
    if erg:
        eh = int(round((ty1 - ty0) * 0.42))
        regions["text"] = (rx0, ty0, rx1, ty1 - eh - g)
        regions["erg"] = (rx0, ty1 - eh, rx1, ty1)
    else:
        regions["text"] = (rx0, ty0, rx1, ty1)
    return regions


def region_size(r: Region) -> tuple[int, int]:
    """``(width, height)`` of a region."""
    return r[2] - r[0], r[3] - r[1]


def ascii_text(text: str) -> str:
    """``text`` with characters the Hershey fonts lack replaced (they draw ASCII only)."""
    import unicodedata

    t = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    return t.replace("\t", " ")


def font_scale(height: int, base: float = 0.5) -> float:
    """A Hershey font scale that reads well on a frame ``height`` pixels tall (``base`` at 720)."""
    return max(0.3, base * height / 720)


def put_text(
    img: np.ndarray, text: str, org: tuple[int, int], scale: float, color=(235, 235, 235), thickness: int = 1, shadow: bool = False
) -> None:
    """Draw ``text`` with its baseline at ``org`` (anti-aliased; with a dark outline if ``shadow``)."""
    text = ascii_text(text)
    if shadow:
        cv2.putText(img, text, org, FONT, scale, (0, 0, 0), thickness + 2, cv2.LINE_AA)
    cv2.putText(img, text, org, FONT, scale, color, thickness, cv2.LINE_AA)


def caption(img: np.ndarray, text: str, scale: float) -> None:
    """A small label on a dark box in the top-left corner of a panel."""
    (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
    p = max(2, int(th * 0.4))
    x1, y1 = min(img.shape[1], tw + 2 * p), min(img.shape[0], th + base + 2 * p)
    img[:y1, :x1] = (img[:y1, :x1].astype(np.uint16) * 2 // 5).astype(np.uint8)
    put_text(img, text, (p, p + th), scale, (240, 240, 240))


class ViewPanels:
    """The egocentric RGB and colour-mapped depth at panel size, for any pose.

    Args:
        width: panel width in pixels.
        height: panel height in pixels.
        sensor_height: camera height above the floor, metres.
        max_depth: depth clip (and colour-map range), metres.
        threads: Taichi threads (Taichi is initialised once per process, by the first caller).
    """

    def __init__(self, width: int, height: int, sensor_height: float = 1.25, max_depth: float = 10.0, threads: int | None = None):
        from tinav.render import Renderer

        self.max_depth = max_depth
        self.renderer = Renderer(width, height, hfov=90.0, sensor_height=sensor_height, max_depth=max_depth, threads=threads)

    def __call__(self, scene, position: np.ndarray, heading: float) -> tuple[np.ndarray, np.ndarray]:
        """``(rgb, depth as RGB)``, each ``(H, W, 3)`` uint8."""
        from tinav.viz import depth_to_rgb

        out = self.renderer.render([scene], np.asarray(position, np.float64)[None], np.array([heading], np.float64))
        return out["rgb"][0], depth_to_rgb(out["depth"][0], self.max_depth)


class MapPanel:
    """A top-down map of one house scaled to fit a panel, with paths, discs, the agent and waypoints.

    Args:
        scene: the house.
        width: panel width in pixels.
        height: panel height in pixels.
    """

    PAD = 0.3  # metres of margin around the house in tinav.topdown.topdown_map

    def __init__(self, scene, width: int, height: int):
        self.scene, self.width, self.height = scene, width, height
        m = 2
        self.ppm = max(1e-3, min((width - 2 * m) / (scene.width + 2 * self.PAD), (height - 2 * m) / (scene.depth + 2 * self.PAD)))
        mw, mh = int((scene.width + 2 * self.PAD) * self.ppm), int((scene.depth + 2 * self.PAD) * self.ppm)
        self.offset = ((width - mw) // 2, (height - mh) // 2)

    def px(self, x: float, z: float) -> tuple[int, int]:
        """Panel pixel of the world point ``(x, z)``."""
        return int(round((x + self.PAD) * self.ppm)) + self.offset[0], int(round((z + self.PAD) * self.ppm)) + self.offset[1]

    def draw(
        self,
        paths: list[tuple[np.ndarray, tuple[int, int, int]]],
        points: list[tuple[np.ndarray, tuple[int, int, int], float]],
        agent: tuple[np.ndarray, float],
        waypoints: np.ndarray | None = None,
        chosen: int | None = None,
        stop: bool = False,
    ) -> np.ndarray:
        """The panel image.

        Args:
            paths: polylines ``((n, 3), rgb)``.
            points: discs ``(position, rgb, radius in metres)``.
            agent: ``(position, heading)``.
            waypoints: ``(K, 3)`` candidate waypoints of the current decision, or None.
            chosen: index of the chosen waypoint, if one was chosen.
            stop: the decision was STOP (a ring around the agent).
        """
        from tinav.topdown import topdown_map

        top = topdown_map(self.scene, self.ppm, paths=paths, points=points, agent=agent)
        img = np.full((self.height, self.width, 3), PANEL, np.uint8)
        ox, oy = self.offset
        th, tw = min(top.shape[0], self.height - oy), min(top.shape[1], self.width - ox)
        img[oy : oy + th, ox : ox + tw] = top[:th, :tw]
        r = max(2, int(round(0.1 * self.ppm)))
        if waypoints is not None:
            at = self.px(agent[0][0], agent[0][2])
            for k, p in enumerate(waypoints):
                q = self.px(p[0], p[2])
                if k == chosen:
                    cv2.line(img, at, q, CHOSEN, max(1, r // 2), cv2.LINE_AA)
                    cv2.circle(img, q, r + 2, CHOSEN, -1, cv2.LINE_AA)
                    cv2.circle(img, q, r + 2, (0, 0, 0), 1, cv2.LINE_AA)
                else:
                    cv2.circle(img, q, r, CANDIDATE, -1, cv2.LINE_AA)
                    cv2.circle(img, q, r, (0, 0, 0), 1, cv2.LINE_AA)
        if stop:
            cv2.circle(img, self.px(agent[0][0], agent[0][2]), 3 * r + 3, CHOSEN, 2, cv2.LINE_AA)
        return img


def _wrap_words(words: Sequence[str], scale: float, width: int) -> list[list[tuple[int, int, int]]]:
    """Greedy line breaking: lines of ``(word index, x, word width)`` within ``width`` pixels."""
    space = cv2.getTextSize(" ", FONT, scale, 1)[0][0]
    lines: list[list[tuple[int, int, int]]] = [[]]
    x = 0
    for i, w in enumerate(words):
        ww = cv2.getTextSize(w, FONT, scale, 1)[0][0]
        if lines[-1] and x + ww > width:
            lines.append([])
            x = 0
        lines[-1].append((i, x, ww))
        x += ww + space
    return lines


class TextPanel:
    """The text panel: a header, the wrapped instruction with attention shading, status and metrics.

    The instruction's layout is computed once: the largest font scale (from the frame height
    down to a legible minimum) at which it fits; if it does not fit even then, it is cut with
    ``...``. Footer lines are reserved for the status and the final metrics (two lines where
    the panel has room, else one; a very small panel also drops the header).

    Args:
        width: panel width in pixels.
        height: panel height in pixels.
        header: the first line (episode, house, agent).
        text: the instruction (or any paragraph).
        frame_height: height of the whole frame, which sets the font size.
    """

    def __init__(self, width: int, height: int, header: str, text: str, frame_height: int):
        self.width, self.height, self.header = width, height, ascii_text(header)
        self.words = [ascii_text(w) or "?" for w in text.split()]
        self.small = font_scale(frame_height, 0.45)
        self.pad = p = max(3, int(round(8 * frame_height / 720)))
        self.line_small = ls = int(cv2.getTextSize("Ag", FONT, self.small, 1)[0][1] * 1.9)
        lh_min = int(cv2.getTextSize("Ag", FONT, 0.3, 1)[0][1] * 2.0)

        def need(header_rows: int, final_rows: int) -> int:
            return 2 * p + (header_rows + 1 + final_rows) * ls + lh_min

        self.show_header = need(1, 1) <= height
        self.final_rows = 2 if need(int(self.show_header), 2) <= height else 1
        top = p + ls * int(self.show_header)
        self.footer = height - p - (1 + self.final_rows) * ls
        avail = max(self.footer - top, 1)
        inner = max(width - 2 * p, 1)
        scale = font_scale(frame_height, 0.75)
        while True:
            lines = _wrap_words(self.words, scale, inner)
            lh = int(cv2.getTextSize("Ag", FONT, scale, 1)[0][1] * 2.0)
            if len(lines) * lh <= avail or scale <= 0.3:
                break
            scale = max(0.3, scale * 0.9)
        keep = max(1, avail // lh)
        self.truncated = len(lines) > keep
        self.lines, self.scale, self.line_h, self.top = lines[:keep], scale, lh, top

    def _small_row(self, img: np.ndarray, row_top: int, text: str, color) -> None:
        asc = cv2.getTextSize("Ag", FONT, self.small, 1)[0][1]
        put_text(img, text, (self.pad, row_top + asc + (self.line_small - asc) // 2), self.small, color)

    def draw(self, weights: np.ndarray | None = None, status: str = "", final: list[str] | None = None, final_color=None) -> np.ndarray:
        """The panel image.

        Args:
            weights: ``(n_words,)`` attention per instruction word (shaded from its min to its max).
            status: the status line (step, distance to goal).
            final: items shown under the status (the metrics), wrapped on the footer lines, or None.
            final_color: their colour.
        """
        img = np.full((self.height, self.width, 3), PANEL, np.uint8)
        p = self.pad
        if self.show_header:
            self._small_row(img, p, self.header, (170, 175, 190))
        w = None
        if weights is not None and len(weights) == len(self.words) and len(weights):
            w = np.asarray(weights, np.float64)
            span = float(w.max() - w.min())
            w = (w - w.min()) / span if span > 1e-12 else np.ones_like(w)  # relative: the most attended words brightest
        asc = cv2.getTextSize("Ag", FONT, self.scale, 1)[0][1]
        for li, line in enumerate(self.lines):
            y = self.top + li * self.line_h + asc + (self.line_h - asc) // 2
            for n, (i, x, ww) in enumerate(line):
                word = self.words[i]
                if self.truncated and li == len(self.lines) - 1 and n == len(line) - 1:
                    word = "..."
                x0 = p + x
                lit = w is not None and w[i] > 0.1
                if lit:
                    hl = np.array(PANEL) + w[i] * (np.array((255, 150, 30)) - np.array(PANEL))
                    cv2.rectangle(img, (x0 - 2, y - asc - 3), (x0 + ww + 2, y + 4), tuple(int(c) for c in hl), -1)
                put_text(img, word, (x0, y), self.scale, (245, 245, 245), 1, shadow=lit)
        if status:
            self._small_row(img, self.footer, status, (200, 205, 215))
        if final:
            rows: list[str] = [""]
            for item in final:
                trial = f"{rows[-1]}  {item}" if rows[-1] else item
                if rows[-1] and cv2.getTextSize(trial, FONT, self.small, 1)[0][0] > self.width - 2 * p:
                    rows.append(item)
                else:
                    rows[-1] = trial
            for r, text in enumerate(rows[: self.final_rows]):
                self._small_row(img, self.footer + (1 + r) * self.line_small, text, final_color or CHOSEN)
        return img


def erg_panel(width: int, height: int, labels: Sequence[str], beta, frame_height: int) -> np.ndarray:
    """A bar strip of the most attended object categories of a Graph-CMA agent's ERG.

    Args:
        width: panel width.
        height: panel height.
        labels: one name per category.
        beta: ``(C,)`` or ``(1, C)`` attention over the categories.
        frame_height: height of the whole frame (sets the font).
    """
    img = np.full((height, width, 3), PANEL, np.uint8)
    b = np.asarray(beta.detach().cpu().numpy() if hasattr(beta, "detach") else beta, np.float64)
    b = b.reshape(-1, b.shape[-1])[0] if b.ndim > 1 else b.reshape(-1)
    n = min(len(b), len(labels))
    if n == 0:
        return img
    s = font_scale(frame_height, 0.4)
    lh = int(cv2.getTextSize("Ag", FONT, s, 1)[0][1] * 1.8)
    pad = max(3, int(round(6 * frame_height / 720)))
    put_text(img, "ERG objects", (pad, pad + lh // 2), s, (170, 175, 190))
    rows = max(1, min(8, (height - 2 * pad - lh) // max(lh, 1)))
    top = np.argsort(-b[:n], kind="stable")[:rows]
    label_w = max(cv2.getTextSize(ascii_text(str(labels[k]))[:14], FONT, s, 1)[0][0] for k in top) + pad
    bmax = max(float(b[top].max()), 1e-9)
    for r, k in enumerate(top):
        y0 = pad + lh + r * lh
        put_text(img, ascii_text(str(labels[k]))[:14], (pad, y0 + int(lh * 0.7)), s)
        bw = int((width - 3 * pad - label_w) * max(float(b[k]), 0.0) / bmax)
        cv2.rectangle(img, (pad + label_w, y0 + lh // 5), (pad + label_w + max(bw, 1), y0 + lh - lh // 5), CHOSEN, -1)
    return img


def compose(width: int, height: int, panels: dict[str, np.ndarray], regions: dict[str, Region], captions: dict[str, str] | None = None):
    """Place panel images into their regions of a ``(height, width, 3)`` frame (resized if needed)."""
    frame = np.full((height, width, 3), BACKGROUND, np.uint8)
    s = font_scale(height, 0.42)
    for name, img in panels.items():
        x0, y0, x1, y1 = regions[name]
        if img.shape[:2] != (y1 - y0, x1 - x0):
            img = cv2.resize(img, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
        frame[y0:y1, x0:x1] = img
        if captions and name in captions:
            caption(frame[y0:y1, x0:x1], captions[name], s)
    return frame


# ---------------------------------------------------------------------------------------------
# Encoding
# ---------------------------------------------------------------------------------------------
class VideoOutput:
    """Frames to an H.264 MP4 (or a GIF), atomically; optionally every N-th frame as a PNG.

    The video goes to a temporary file in the output's folder (``.NAME.tmp.mp4``, keeping a
    suffix that tells the container) and is renamed to ``out`` by :meth:`close`; :meth:`abort`
    (or leaving the ``with`` block by an exception) deletes it. The MP4 is encoded by the
    ``imageio-ffmpeg`` binary (libx264, yuv420p); if that is unavailable or fails to start, by
    OpenCV's ``mp4v`` writer, with a warning on stderr.

    Args:
        out: the file to write.
        size: ``(width, height)``.
        fps: frames per second.
        gif: write a GIF (Pillow) instead of an MP4.
        png_every: also write frames ``0, N, 2N, ...`` to ``<out stem>_frames/frame_00000.png``.
        threads: encoder threads (None: ffmpeg's choice).
    """

    def __init__(self, out: Path, size: tuple[int, int], fps: int, gif: bool = False, png_every: int | None = None, threads=None):
        self.out, self.size, self.fps, self.gif, self.png_every, self.threads = Path(out), size, fps, gif, png_every, threads
        self.tmp = self.out.with_name(f".{self.out.name}.tmp.{'gif' if gif else 'mp4'}")
        self.png_dir = self.out.with_name(f"{self.out.stem}_frames") if png_every else None
        self.frames = 0
        self._ffmpeg = self._cv2 = None
        self._gif: list = []
        self.encoder = "pillow-gif" if gif else None

    def __enter__(self) -> VideoOutput:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def _open(self, first: np.ndarray) -> None:
        gen = None
        try:
            import imageio_ffmpeg

            params = ["-f", "mp4", "-movflags", "+faststart"] + (["-threads", str(self.threads)] if self.threads else [])
            gen = imageio_ffmpeg.write_frames(
                str(self.tmp),
                self.size,
                fps=self.fps,
                codec="libx264",
                pix_fmt_out="yuv420p",
                macro_block_size=2,
                quality=6,
                ffmpeg_log_level="error",
                output_params=params,
            )
            gen.send(None)
            gen.send(first)
            self._ffmpeg, self.encoder = gen, "libx264"
            return
        except Exception as e:  # missing package or binary, no libx264, ffmpeg died at start
            if gen is not None:
                with contextlib.suppress(Exception):
                    gen.close()
            self._remove_tmp()
            print(f"warning: imageio-ffmpeg unavailable ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
                  "writing MPEG-4 part 2 (mp4v) with OpenCV instead of H.264", file=sys.stderr)  # fmt: skip
        self._cv2 = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(self.fps), self.size)
        if not self._cv2.isOpened():
            raise OSError(f"{self.out}: neither imageio-ffmpeg nor OpenCV could open a video writer")
        self.encoder = "mp4v"
        self._cv2.write(first[:, :, ::-1])

    def write(self, frame: np.ndarray) -> None:
        """Append one ``(H, W, 3)`` uint8 RGB frame."""
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        if frame.shape != (self.size[1], self.size[0], 3):
            raise ValueError(f"VideoOutput: frame shape {frame.shape} is not {(self.size[1], self.size[0], 3)}")
        if self.png_every and self.frames % self.png_every == 0:
            self._png(frame)
        if self.gif:
            from PIL import Image

            self._gif.append(Image.fromarray(frame).quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE))
        elif self._ffmpeg is None and self._cv2 is None:
            self._open(frame)
        elif self._ffmpeg is not None:
            self._ffmpeg.send(frame)
        else:
            self._cv2.write(frame[:, :, ::-1])
        self.frames += 1

    def _png(self, frame: np.ndarray) -> None:
        self.png_dir.mkdir(exist_ok=True)
        ok, buf = cv2.imencode(".png", frame[:, :, ::-1])
        if not ok:
            raise OSError(f"{self.png_dir}: could not encode a PNG")
        path = self.png_dir / f"frame_{self.frames:05d}.png"
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(buf.tobytes())
        os.replace(tmp, path)

    def close(self) -> None:
        """Finish the file and move it to ``out``."""
        if self.frames == 0:
            self.abort()
            raise OSError(f"{self.out}: no frames to write")
        if self.gif:
            first, *rest = self._gif
            first.save(self.tmp, format="GIF", save_all=True, append_images=rest, duration=1000 / self.fps, loop=0)
            self._gif = []
        elif self._ffmpeg is not None:
            self._ffmpeg.close()
            self._ffmpeg = None
        else:
            self._cv2.release()
            self._cv2 = None
        os.replace(self.tmp, self.out)

    def abort(self) -> None:
        """Stop encoding and delete the temporary file."""
        with contextlib.suppress(Exception):
            if self._ffmpeg is not None:
                self._ffmpeg.close()
        with contextlib.suppress(Exception):
            if self._cv2 is not None:
                self._cv2.release()
        self._ffmpeg = self._cv2 = None
        self._gif = []
        self._remove_tmp()

    def _remove_tmp(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.tmp.unlink()


# ---------------------------------------------------------------------------------------------
# The episode
# ---------------------------------------------------------------------------------------------
@dataclass
class Moment:
    """One frame's state of the episode.

    Attributes:
        position: agent floor position ``(3,)``.
        heading: agent heading, radians.
        trajectory: ``(n, 3)`` positions so far.
        steps: env steps taken (decisions, for a waypoint agent).
        forward_steps: low-level path entries so far (``len(trajectory) - 1``).
        distance: geodesic distance to goal, metres.
        decision: the overlay of the decision being carried out (see :func:`snapshot`).
        metrics: the episode's metrics, on the final frames.
    """

    position: np.ndarray
    heading: float
    trajectory: np.ndarray
    steps: int
    forward_steps: int
    distance: float
    decision: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, float] | None = None


def _numpy(x) -> np.ndarray:
    return np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x)


def _get(obj, name: str):
    return obj[name] if isinstance(obj, dict) else getattr(obj, name)


def snapshot(last: dict, position: np.ndarray, heading: float) -> dict[str, Any]:
    """What a frame draws of an actor's decision (``actor.last``) taken at a pose.

    Returns:
        ``waypoints`` ``(K', 3)`` world points of the valid candidates, ``chosen`` (index into
        them or None), ``stop`` (the decision was STOP), ``text`` ``(M,)`` token attention, and
        ``erg`` ``(labels, beta)``; each only where the actor provides it.
    """
    out: dict[str, Any] = {}
    cands = last.get("candidates")
    if cands is not None:
        head, dist, mask = (_numpy(_get(cands, k))[0] for k in ("heading", "distance", "mask"))
        choice = int(_numpy(last["choice"]).reshape(-1)[0]) if last.get("choice") is not None else None
        valid = np.flatnonzero(mask)
        ang = heading + head[valid]
        out["waypoints"] = position[None] + np.stack([-np.sin(ang) * dist[valid], np.zeros(len(valid)), -np.cos(ang) * dist[valid]], 1)
        out["chosen"] = int(np.flatnonzero(valid == choice)[0]) if choice is not None and choice in valid else None
        out["stop"] = choice is not None and choice >= len(mask)
    text = (last.get("attention") or {}).get("text")
    if text is not None:
        out["text"] = _numpy(text).reshape(-1, _numpy(text).shape[-1])[0].astype(np.float64)
    erg = last.get("erg")
    if erg:
        out["erg"] = (list(erg["labels"]), _numpy(erg["beta"]))
    return out


def token_words(text: str, n_tokens: int, tokenizer=None, max_tokens: int = 128) -> np.ndarray:
    """The whitespace-word index of each of ``n_tokens`` instruction tokens (MiniLM, CLS/SEP dropped).

    With ``tokenizer`` (a fast Hugging Face tokenizer) the tokens' character offsets decide;
    without one, or if its token count differs, tokens are spread over the words proportionally.
    """
    spans = [m.span() for m in re.finditer(r"\S+", text)]
    nw = max(len(spans), 1)
    if tokenizer is not None:
        try:
            enc = tokenizer(text, return_offsets_mapping=True, truncation=True, max_length=max_tokens + 2)
            offs = enc["offset_mapping"][1:-1]
            if len(offs) == n_tokens:
                starts = [s for s, _ in spans]
                return np.array([max(0, bisect.bisect_right(starts, a) - 1) for a, _ in offs], np.int64)
        except Exception:  # a slow tokenizer without offsets: the approximation below
            pass
    return np.minimum((np.arange(n_tokens) * nw) // max(n_tokens, 1), nw - 1).astype(np.int64)


def word_weights(token_attention: np.ndarray, words_of_tokens: np.ndarray, n_words: int) -> np.ndarray:
    """Sum token attention ``(M,)`` over the words the tokens belong to."""
    m = min(len(token_attention), len(words_of_tokens))
    return np.bincount(words_of_tokens[:m], weights=token_attention[:m], minlength=n_words)[:n_words]


def _wrap_angle(a: float) -> float:
    return float(math.atan2(math.sin(a), math.cos(a)))


def episode_moments(env, actor, episode_id: int, seed: int, waypoint: bool) -> Iterator[Moment]:
    """Play one episode and yield the frames' states of its smooth motion, then the final one with metrics.

    The first moment is the start pose (with the first decision's overlay). After every env
    step: a waypoint decision's turn, at most 15° per frame, then one moment per forward step;
    a low-level step is one moment. The last moment carries ``metrics`` (an episode cut short
    by its consumer never gets there).
    """
    from tinav.metrics import METRIC_KEYS

    core = env.core
    obs, info = env.reset(seed=seed, options={"episode_id": episode_id})
    fresh = np.array([True])

    def dist(p: np.ndarray) -> float:
        f = core.fields[0]
        return float(f.distance(p)) if f is not None else float("nan")

    actions = actor.act(env, obs, info, fresh)
    decision = snapshot(actor.last, core.position[0].copy(), float(core.heading[0]))
    path = np.stack(core.path[0])
    yield Moment(core.position[0].copy(), float(core.heading[0]), path, 0, 0, float(core.distance[0]), decision)
    while True:
        h0, p0, n0 = float(core.heading[0]), core.position[0].copy(), len(core.path[0])
        obs, _, term, trunc, info = env.step(actions)
        fresh = np.array([False])
        h1 = float(core.heading[0])
        path = np.stack(core.path[0])
        steps = int(core.steps[0])
        if waypoint:
            delta = _wrap_angle(h1 - h0)
            n_turn = int(math.ceil(abs(delta) / TURN_STEP - 1e-9))
            moves = len(path) > n0
            for i in range(1, n_turn + (0 if moves else 1)):
                yield Moment(p0, h0 + delta * i / n_turn, path[:n0], steps, n0 - 1, dist(p0), decision)
        for j in range(n0, len(path)):
            d = float(core.distance[0]) if j == len(path) - 1 else dist(path[j])
            yield Moment(path[j].copy(), h1, path[: j + 1], steps, j, d, decision)
        if term[0] or trunc[0]:
            break
        actions = actor.act(env, obs, info, fresh)
        decision = snapshot(actor.last, core.position[0].copy(), h1)
    metrics = {k: float(np.asarray(info[k])[0]) for k in METRIC_KEYS if k in info}
    metrics["stopped"] = float(bool(term[0]))
    pos, heading = core.position[0].copy(), float(core.heading[0])
    yield Moment(pos, heading, path, int(core.steps[0]), len(path) - 1, float(core.distance[0]), decision, metrics)


def metric_lines(metrics: dict[str, float]) -> list[str]:
    """The final frames' metric items: SR, SPL, NE, TL, nDTW."""
    items = []
    for key, name, fmt in (
        ("success", "SR", "{:.0f}"),
        ("spl", "SPL", "{:.2f}"),
        ("navigation_error", "NE", "{:.2f} m"),
        ("trajectory_length", "TL", "{:.2f} m"),
        ("ndtw", "nDTW", "{:.2f}"),
    ):
        if key in metrics and math.isfinite(metrics[key]):
            items.append(f"{name} {fmt.format(metrics[key])}")
    if not items:
        return ["no metrics (no goal in this split)"]
    verdict = "SUCCESS" if metrics.get("success", 0.0) > 0 else "FAILURE"
    return [verdict if metrics.get("stopped", 1.0) else f"{verdict} (step limit)", *items]


class EpisodeRenderer:
    """Turn :class:`Moment` s of one episode into frames.

    Args:
        size: ``(width, height)`` of the video.
        core: the env's ``BatchCore`` (house, episode, sensor and success settings of row 0).
        agent_name: shown in the header.
        split: shown in the header.
        waypoint: the agent decides waypoints (status shows decisions and forward steps).
        tokenizer: MiniLM's tokenizer, to map token attention onto words.
        threads: Taichi threads.
    """

    def __init__(self, size: tuple[int, int], core, agent_name: str, split: str, waypoint: bool, tokenizer=None, threads=None):
        self.w, self.h = size
        self.core, self.waypoint = core, waypoint
        self.scene, self.episode = core.scene[0], core.episode[0]
        base = layout(self.w, self.h)
        vw, vh = region_size(base["rgb"])
        self.views = ViewPanels(vw, vh, core.cfg.sensor_height, core.cfg.max_depth, threads)
        self.map = MapPanel(self.scene, *region_size(base["map"]))
        e = self.episode
        header = f"{split} | episode {e.episode_id} | {e.scene_id} | {agent_name}"
        self.texts = {
            erg: TextPanel(*region_size(layout(self.w, self.h, erg)["text"]), header, e.instruction_text, self.h) for erg in (False, True)
        }
        self.n_words = len(self.texts[False].words)
        self.tokenizer = tokenizer
        self._token_words: dict[int, np.ndarray] = {}

    def _weights(self, attn: np.ndarray | None) -> np.ndarray | None:
        if attn is None:
            return None
        m = len(attn)
        if m not in self._token_words:
            self._token_words[m] = token_words(self.episode.instruction_text, m, self.tokenizer)
        return word_weights(attn, self._token_words[m], self.n_words)

    def frame(self, m: Moment) -> np.ndarray:
        """The frame of one moment."""
        e, dec = self.episode, m.decision
        regions = layout(self.w, self.h, erg="erg" in dec)
        rgb, depth = self.views(self.scene, m.position, m.heading)
        paths = [] if e.reference_path is None else [(np.asarray(e.reference_path), GREEN)]
        paths.append((m.trajectory, RED))
        points = [] if e.goal_position is None else [(np.asarray(e.goal_position), GREEN, self.core.cfg.success_distance)]
        top = self.map.draw(paths, points, (m.position, m.heading), dec.get("waypoints"), dec.get("chosen"), bool(dec.get("stop")))
        dist = f"{m.distance:.2f} m" if math.isfinite(m.distance) else "n/a"
        if self.waypoint:
            status = f"decision {m.steps} | {m.forward_steps} steps | to goal {dist}"
        else:
            status = f"step {m.steps} | to goal {dist}"
        final = color = None
        if m.metrics is not None:
            final = metric_lines(m.metrics)
            color = GREEN if m.metrics.get("success", 0.0) > 0 else (255, 120, 90)
        panels = {"rgb": rgb, "depth": depth, "map": top}
        panels["text"] = self.texts["erg" in dec].draw(self._weights(dec.get("text")), status, final, color)
        if "erg" in dec:
            labels, beta = dec["erg"]
            panels["erg"] = erg_panel(*region_size(regions["erg"]), labels, beta, self.h)
        return compose(self.w, self.h, panels, regions, {"rgb": "RGB", "depth": "depth", "map": "map"})


# ---------------------------------------------------------------------------------------------
# Agents
# ---------------------------------------------------------------------------------------------
def make_actor(cfg: DemoConfig, episode) -> tuple[Any, str, int, bool, Any, bool]:
    """The actor, env id, observation size, whether it decides waypoints, MiniLM's tokenizer, and semantic sensing."""
    from tinav.agent import actors

    if cfg.agent == "checkpoint":
        from tinav.agent.text import MiniLM
        from tinav.eval import load_checkpoint
        from tinav.train import _text_features

        agent, tcfg = load_checkpoint(cfg.checkpoint)
        minilm = MiniLM()
        feats = _text_features(minilm, [episode], False)
        semantic = hasattr(agent, "erg")  # the +ERG agents detect objects in the semantic sensor (as tinav.eval)
        if tcfg.model in ("bg-cma", "graph-cma"):
            actor = actors.WaypointPolicyActor(agent, feats, tcfg.max_candidates)
            return actor, "tinav/VLNCE-Waypoint-v0", tcfg.view_size, True, minilm.tokenizer, semantic
        return actors.LowLevelPolicyActor(agent, feats), "tinav/VLNCE-v0", tcfg.view_size, False, minilm.tokenizer, semantic
    freq, forward_steps = np.ones(4), 0
    if cfg.agent == "random":
        from tinav.eval import train_action_statistics

        try:
            freq, forward_steps = train_action_statistics(cfg.data)
        except SystemExit:  # no train split: VLN-CE's R2R frequencies, roughly
            freq, forward_steps = np.array(UNIFORM_FREQ), 0
    return actors.LowLevelBaseline(cfg.agent, freq, forward_steps, cfg.seed), "tinav/VLNCE-v0", 32, False, None, False


def _validate(cfg: DemoConfig) -> tuple[tuple[int, int], Path, Any]:
    """Check every argument before anything heavy runs; the size, the split file and the episode."""
    from tinav.data import load_split

    size = parse_size(cfg.size)
    if cfg.fps < 1:
        raise SystemExit(f"--fps must be >= 1, got {cfg.fps}")
    if cfg.max_frames is not None and cfg.max_frames < 1:
        raise SystemExit(f"--max-frames must be >= 1, got {cfg.max_frames}")
    if cfg.png_every is not None and cfg.png_every < 1:
        raise SystemExit(f"--png-every must be >= 1, got {cfg.png_every}")
    check_output(cfg.out)
    if cfg.agent == "checkpoint":
        if cfg.checkpoint is None:
            raise SystemExit("--agent checkpoint needs --checkpoint PATH")
        if not Path(cfg.checkpoint).is_file():
            raise SystemExit(f"{cfg.checkpoint}: no such checkpoint file")
    split_file = Path(cfg.data) / cfg.split / f"{cfg.split}.json.gz"
    if not split_file.is_file():
        raise SystemExit(f"{split_file}: no such split file (--data {cfg.data} --split {cfg.split})")
    try:
        episodes, _ = load_split(split_file)
    except Exception as e:
        raise SystemExit(f"{split_file}: not a readable split ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
    if not episodes:
        raise SystemExit(f"{split_file}: the split has no episodes")
    if cfg.episode is None:
        return size, split_file, episodes[0]
    match = [e for e in episodes if e.episode_id == cfg.episode]
    if not match:
        ids = sorted(e.episode_id for e in episodes)
        raise SystemExit(f"episode {cfg.episode} is not in split {cfg.split} ({split_file}: ids {ids[0]}..{ids[-1]}, {len(ids)} episodes)")
    return size, split_file, match[0]


def render_demo(cfg: DemoConfig, progress: bool | None = None) -> dict:
    """Play the episode, write the video and return a summary (out, frames, seconds, metrics).

    Args:
        cfg: the arguments.
        progress: a tqdm bar over frames (None: when stderr is a terminal).
    """
    import gymnasium as gym
    import torch
    from tqdm import tqdm

    import tinav.envs  # noqa: F401
    from tinav.runtime import init_taichi

    t0 = time.perf_counter()
    size, _, episode = _validate(cfg)
    threads = init_taichi(cfg.threads)
    torch.set_num_threads(threads)
    torch.manual_seed(cfg.seed)
    actor, env_id, view, waypoint, tokenizer, semantic = make_actor(cfg, episode)
    kwargs = {"semantic": True} if semantic else {}
    env = gym.make_vec(
        env_id, num_envs=1, vectorization_mode="vector_entry_point", data=cfg.data, split=cfg.split, width=view, height=view, **kwargs
    )
    progress = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=cfg.max_frames, desc=f"demo {cfg.agent} ep {episode.episode_id}", unit="frame", disable=not progress, leave=False)
    metrics: dict[str, float] = {}
    renderer = None
    try:
        with VideoOutput(cfg.out, size, cfg.fps, cfg.gif, cfg.png_every, cfg.threads) as video:
            for m in episode_moments(env, actor, episode.episode_id, cfg.seed, waypoint):
                if renderer is None:
                    renderer = EpisodeRenderer(size, env.core, cfg.agent, cfg.split, waypoint, tokenizer, cfg.threads)
                frame = renderer.frame(m)
                repeat = cfg.fps if m.metrics is not None else 1  # hold the last frame a second
                for _ in range(repeat):
                    if cfg.max_frames is not None and video.frames >= cfg.max_frames:
                        break
                    video.write(frame)
                    bar.update()
                if m.metrics is not None:
                    metrics = m.metrics
                if cfg.max_frames is not None and video.frames >= cfg.max_frames:
                    break
    except (ValueError, OSError) as e:
        raise SystemExit(f"error: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    finally:
        bar.close()
        env.close()
    return {
        "out": str(cfg.out),
        "frames": video.frames,
        "seconds": round(video.frames / cfg.fps, 3),
        "size": f"{size[0]}x{size[1]}",
        "encoder": video.encoder,
        "episode": int(episode.episode_id),
        "agent": cfg.agent,
        "metrics": metrics,
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def main(argv: Sequence[str] | None = None) -> dict:
    """Parse ``argv`` (default: the command line), render the demo, print a one-line JSON summary."""
    cfg = tyro.cli(DemoConfig, args=None if argv is None else list(argv))
    summary = render_demo(cfg)
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
