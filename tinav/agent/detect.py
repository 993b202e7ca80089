"""Object detections over the candidate views of a step (the ERG's input; Graph-CMA §3.2).

The paper runs a Faster R-CNN (Visual Genome) on the RGB image of each candidate waypoint. Here the
detector is built from the semantic sensor, which knows every instance and its category:

- an instance is detected in a view when it covers at least ``min_pixels`` pixels;
- its confidence ``q = (1 - exp(-area / area_scale)) · exp(-max(distance - 1, 0) / distance_scale)``
  grows with the share of the image it covers and falls with its median depth (metres);
- the ``semantic`` detector adds Faster-R-CNN-like noise: each detection is missed with probability
  ``miss · (1 - q)`` (faint objects are missed more), its label is swapped for a look-alike category
  (sofa/armchair, table/desk, ...) with probability ``confuse``, and each view gets
  ``Poisson(false_positives)`` spurious detections of random categories with confidence in
  ``[0.05, 0.3]``;
- ``oracle`` is the same without noise (the ablation).

Noise is drawn from a generator seeded by ``(seed, episode id, step)``, so a run's detections do not
depend on the batch it is in. Categories are indexed as :data:`tinav.scene.categories.CATEGORY_NAMES`
(U = 100), which are also the object words of the instructions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tinav.scene.categories import CATEGORY_INDEX, CATEGORY_NAMES, NUM_CATEGORIES, look_alikes


@dataclass(frozen=True)
class Detection:
    """One detected object.

    Attributes:
        category: index into ``CATEGORY_NAMES``.
        confidence: ``q`` in (0, 1].
        heading: ``φ``, the heading of the view it was seen in, relative to the agent (radians).
        bbox: ``(x0, y0, x1, y1)`` pixel bounds in that view (inclusive).
        view: the candidate index it was seen in.
        instance: the semantic instance it is of (0: a false positive, of no instance).
    """

    category: int
    confidence: float
    heading: float
    bbox: tuple[int, int, int, int]
    view: int
    instance: int = 0


@dataclass
class DetectorConfig:
    """Detector settings (the defaults give the ``semantic`` detector)."""

    kind: str = "semantic"
    """``semantic`` (noisy) or ``oracle`` (no noise)."""
    min_pixels: int = 12
    """Pixels an instance must cover to be detected."""
    area_scale: float = 0.03
    """Image share at which confidence from area reaches 63 %."""
    distance_scale: float = 6.0
    """Metres over which confidence falls by e beyond 1 m."""
    miss: float = 0.3
    """Miss probability of a detection of confidence 0 (scaled by ``1 - q``)."""
    confuse: float = 0.1
    """Probability that a label is swapped for a look-alike category."""
    false_positives: float = 0.2
    """Mean spurious detections per view."""
    seed: int = 0
    """Seed of the noise."""


_LOOK_ALIKES = [np.array([CATEGORY_INDEX[n] for n in look_alikes(name) if n in CATEGORY_INDEX], dtype=np.int64) for name in CATEGORY_NAMES]


class Detector:
    """Detections from semantic views.

    Args:
        cfg: settings.
    """

    def __init__(self, cfg: DetectorConfig | None = None):
        self.cfg = cfg or DetectorConfig()
        if self.cfg.kind not in ("semantic", "oracle"):
            raise ValueError(f"detector: kind must be 'semantic' or 'oracle', got {self.cfg.kind!r}")

    def detect(
        self,
        semantic: np.ndarray,
        depth: np.ndarray,
        headings: np.ndarray,
        categories: dict[int, int],
        key: tuple[int, ...] = (),
    ) -> list[Detection]:
        """Detect the objects in the ``k`` candidate views of one agent.

        Args:
            semantic: ``(k, H, W)`` instance ids (0 = structure).
            depth: ``(k, H, W)`` depth in metres.
            headings: ``(k,)`` view headings relative to the agent.
            categories: instance id → category index of the house.
            key: ``(episode id, step)``, the noise seed with ``cfg.seed``.

        Returns:
            The detections, in view order.
        """
        cfg = self.cfg
        rng = np.random.default_rng([cfg.seed, *[int(x) % (2**31) for x in key]]) if cfg.kind == "semantic" else None
        stats = instance_stats(semantic, depth)
        out: list[Detection] = []
        area_total = semantic[0].size if len(semantic) else 0
        g = 0
        for j in range(len(semantic)):
            # This view's instances, in id order (the noise is drawn in that order).
            while g < len(stats.view) and stats.view[g] == j:
                inst, count = int(stats.instance[g]), int(stats.count[g])
                k, g = g, g + 1
                if count < cfg.min_pixels or inst not in categories:
                    continue
                dist = float(stats.median_depth[k])
                q = (1.0 - math.exp(-count / area_total / cfg.area_scale)) * math.exp(-max(dist - 1.0, 0.0) / cfg.distance_scale)
                cat = categories[inst]
                if rng is not None:
                    if rng.random() < cfg.miss * (1.0 - q):
                        continue
                    alikes = _LOOK_ALIKES[cat]
                    if len(alikes) and rng.random() < cfg.confuse:
                        cat = int(alikes[rng.integers(len(alikes))])
                bbox = tuple(int(v) for v in stats.bbox[k])
                out.append(Detection(int(cat), float(q), float(headings[j]), bbox, j, inst))
            if rng is not None:
                h, w = semantic[j].shape
                for _ in range(rng.poisson(cfg.false_positives)):
                    x0, y0 = int(rng.integers(w)), int(rng.integers(h))
                    box = (x0, y0, min(w - 1, x0 + int(rng.integers(1, w // 2 + 1))), min(h - 1, y0 + int(rng.integers(1, h // 2 + 1))))
                    out.append(Detection(int(rng.integers(NUM_CATEGORIES)), float(rng.uniform(0.05, 0.3)), float(headings[j]), box, j))
        return out


@dataclass
class InstanceStats:
    """Per (view, instance) pixel statistics of ``k`` semantic views, sorted by view, then instance id."""

    view: np.ndarray  # (m,) view index
    instance: np.ndarray  # (m,) instance id (> 0)
    count: np.ndarray  # (m,) pixels
    median_depth: np.ndarray  # (m,) median depth of its pixels, as np.median gives it
    bbox: np.ndarray  # (m, 4) x0, y0, x1, y1 (inclusive)


def instance_stats(semantic: np.ndarray, depth: np.ndarray) -> InstanceStats:
    """Every instance's pixel count, median depth and box in each view, in one sort over all views.

    Args:
        semantic: ``(k, H, W)`` instance ids (0 = structure).
        depth: ``(k, H, W)`` depth.
    """
    k, h, w = semantic.shape
    sem = semantic.reshape(k, h * w).astype(np.int64)
    view, pix = np.nonzero(sem > 0)
    inst = sem[view, pix]
    d = depth.reshape(k, h * w)[view, pix]
    if not np.issubdtype(d.dtype, np.floating):
        d = d.astype(np.float64)  # np.median's mean of two integers is a float
    # Group by (view, instance), and by depth inside a group, for the medians. The envs' float32
    # depth (never negative) sorts as its bits, so one int64 key does it, 2-3 times faster.
    bits = d.view(np.int32) if d.dtype == np.float32 else None
    if bits is not None and len(d) and k < 2**11 and inst.max() < 2**20 and bits.min() >= 0:  # no sign bit (not even -0.0)
        order = np.argsort((view << 52) | (inst << 32) | bits.astype(np.int64))
    else:
        order = np.lexsort((d, inst, view))
    view, pix, inst, d = view[order], pix[order], inst[order], d[order]
    if len(view):
        new = np.concatenate([[True], (view[1:] != view[:-1]) | (inst[1:] != inst[:-1])])
    else:
        new = np.zeros(0, bool)
    start = np.flatnonzero(new)
    count = np.diff(np.append(start, len(view)))
    lo, hi = d[start + (count - 1) // 2], d[start + count // 2]
    median = np.where(count % 2 == 1, lo, (lo + hi) / 2).astype(d.dtype, copy=False)  # np.median's mean of the middle two
    if len(start) and np.isnan(d).any():
        median[np.add.reduceat(np.isnan(d), start) > 0] = np.nan  # as np.median: NaN wherever one pixel is
    ys, xs = pix // w, pix % w
    if len(start):
        lo_xy = np.minimum.reduceat(xs, start), np.minimum.reduceat(ys, start)
        bbox = np.stack([*lo_xy, np.maximum.reduceat(xs, start), np.maximum.reduceat(ys, start)], axis=1)
    else:
        bbox = np.zeros((0, 4), np.int64)
    return InstanceStats(view[start], inst[start], count, median, bbox)


def scene_categories(scene) -> dict[int, int]:
    """Instance id → category index of a house's objects."""
    return {o.instance_id: CATEGORY_INDEX[o.category] for o in scene.objects if o.category in CATEGORY_INDEX}
