"""The panels of a demo frame, and their composition into the frame.

:func:`layout` splits a frame into regions, the panels draw into them, :func:`compose` places them:

- :class:`ViewPanels`: the egocentric RGB and colour-mapped depth at panel size, for any pose;
- :class:`MapPanel`: the top-down map scaled to its panel, with paths, discs, the agent and waypoints;
- :class:`TextPanel`: a header, the wrapped instruction shaded by attention, a status line and metrics;
- :func:`erg_panel`: a bar strip of a Graph-CMA agent's most attended object categories;
- :func:`semantic_map_panel`: a SASRA agent's egocentric semantic map, heading up.

Text is drawn with OpenCV's Hershey font (ASCII only: see :func:`ascii_text`). ``tinav.demo`` and
``demos/house_tour.py`` build their frames from these.
"""

from __future__ import annotations

import unicodedata
from collections.abc import Sequence

import cv2
import numpy as np

from tinav.render import Renderer
from tinav.viz.colors import BACKGROUND, CANDIDATE, CHOSEN, PANEL, depth_to_rgb, map_labels_to_rgb
from tinav.viz.topdown import topdown_map

Region = tuple[int, int, int, int]

FONT = cv2.FONT_HERSHEY_SIMPLEX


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
        self.max_depth = max_depth
        self.renderer = Renderer(width, height, hfov=90.0, sensor_height=sensor_height, max_depth=max_depth, threads=threads)

    def __call__(self, scene, position: np.ndarray, heading: float) -> tuple[np.ndarray, np.ndarray]:
        """``(rgb, depth as RGB)``, each ``(H, W, 3)`` uint8."""
        out = self.renderer.render([scene], np.asarray(position, np.float64)[None], np.array([heading], np.float64))
        return out["rgb"][0], depth_to_rgb(out["depth"][0], self.max_depth)


class MapPanel:
    """A top-down map of one house scaled to fit a panel, with paths, discs, the agent and waypoints.

    Args:
        scene: the house.
        width: panel width in pixels.
        height: panel height in pixels.
    """

    PAD = 0.3  # metres of margin around the house in tinav.viz.topdown.topdown_map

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


def erg_panel(width: int, height: int, labels: Sequence[str], weights, frame_height: int, detected=None) -> np.ndarray:
    """A bar strip of the most attended object categories of a Graph-CMA agent's ERG, on an absolute scale.

    Each bar is its category's weight with the strip's full width at 1 (all the attention), and its percentage is
    written beside it; a thin mark on every bar is the share each detected category would get under uniform
    attention over the detected ones, so that a uniform attention looks uniform (every bar at the mark).

    Args:
        width: panel width.
        height: panel height.
        labels: one name per category.
        weights: ``(C,)`` or ``(1, C)`` attention over the categories (the text-keyed ``Ô``'s).
        frame_height: height of the whole frame (sets the font).
        detected: ``(C,)`` bool, the detected categories (None: the uniform mark is over all ``C``).
    """
    img = np.full((height, width, 3), PANEL, np.uint8)
    b = np.asarray(weights.detach().cpu().numpy() if hasattr(weights, "detach") else weights, np.float64)
    b = b.reshape(-1, b.shape[-1])[0] if b.ndim > 1 else b.reshape(-1)
    n = min(len(b), len(labels))
    if n == 0:
        return img
    s = font_scale(frame_height, 0.4)
    lh = int(cv2.getTextSize("Ag", FONT, s, 1)[0][1] * 1.8)
    pad = max(3, int(round(6 * frame_height / 720)))
    det = np.ones(n, bool) if detected is None else np.asarray(detected, bool).reshape(-1)[:n]
    uniform = 1.0 / max(int(det.sum()), 1)
    put_text(img, f"ERG objects (by the instruction; | = uniform {100 * uniform:.0f}%)", (pad, pad + lh // 2), s, (170, 175, 190))
    rows = max(1, min(8, (height - 2 * pad - lh) // max(lh, 1)))
    top = np.argsort(-b[:n], kind="stable")[:rows]
    label_w = max(cv2.getTextSize(ascii_text(str(labels[k]))[:14], FONT, s, 1)[0][0] for k in top) + pad
    pct_w = cv2.getTextSize("100%", FONT, s, 1)[0][0] + pad
    full = max(width - 3 * pad - label_w - pct_w, 1)
    for r, k in enumerate(top):
        y0 = pad + lh + r * lh
        x0 = pad + label_w
        put_text(img, ascii_text(str(labels[k]))[:14], (pad, y0 + int(lh * 0.7)), s)
        bw = int(round(full * min(max(float(b[k]), 0.0), 1.0)))
        cv2.rectangle(img, (x0, y0 + lh // 5), (x0 + max(bw, 1), y0 + lh - lh // 5), CHOSEN, -1)
        xu = x0 + int(round(full * uniform))
        cv2.line(img, (xu, y0 + lh // 8), (xu, y0 + lh - lh // 8), (235, 235, 235), 1)
        put_text(img, f"{100 * float(b[k]):.0f}%", (x0 + full + pad, y0 + int(lh * 0.7)), s)
    return img


def semantic_map_panel(width: int, height: int, labels: np.ndarray, frame_height: int) -> np.ndarray:
    """A SASRA agent's egocentric map ``(K, K)`` labels, square cells centred in the panel, the agent a triangle at the centre."""
    img = np.full((height, width, 3), PANEL, np.uint8)
    k = labels.shape[0]
    s = font_scale(frame_height, 0.4)
    lh = int(cv2.getTextSize("Ag", FONT, s, 1)[0][1] * 1.8)
    pad = max(3, int(round(6 * frame_height / 720)))
    put_text(img, "SASRA map (heading up)", (pad, pad + lh // 2), s, (170, 175, 190))
    side = max(k, min(width - 2 * pad, height - 2 * pad - lh) // k * k)
    cells = cv2.resize(map_labels_to_rgb(labels), (side, side), interpolation=cv2.INTER_NEAREST)
    x0, y0 = (width - side) // 2, pad + lh + max(0, (height - pad - lh - side) // 2)
    h, w = min(side, height - y0), min(side, width - x0)
    img[y0 : y0 + h, x0 : x0 + w] = cells[:h, :w]
    c, r = x0 + side // 2, y0 + side // 2
    a, b = side // (2 * k) + 2, side // (3 * k) + 1
    tri = np.array([[c, r - a], [c - b, r + b], [c + b, r + b]])
    cv2.fillPoly(img, [tri.astype(np.int32)], CHOSEN)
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
