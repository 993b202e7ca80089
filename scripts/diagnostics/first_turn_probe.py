"""How much the instruction's first words say about the path's first leg: a diagnostic of what an agent could read.

For each episode, the direction of the reference path's first node more than 1.5 m from the start, relative to the
start heading (straight within 30°, back beyond 135°, else left or right), against the first turn word among the
instruction's first 8 tokens ("around", else "left", else "right", else none). Prints, and writes as JSON, the
joint counts, the accuracy of reading the word (left → left, right → right, around → back, none → the most frequent
class among the none episodes), the accuracy of the best guess without it (the most frequent class), and the mutual
information in bits. No rendering: the dataset files alone.

Usage: python scripts/diagnostics/first_turn_probe.py DATA OUT.json [--splits train val_unseen]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from tinav.data.episodes import load_split, quaternion_to_heading, tokenize
from tinav.io import atomic_write

CLASSES = ("straight", "left", "right", "back")
WORDS = ("around", "left", "right", "none")
READ = {"around": "back", "left": "left", "right": "right"}


def first_leg(e) -> str:
    """The class of the first reference node beyond 1.5 m (forward is -z; a positive heading turns left)."""
    s = np.asarray(e.start_position, float)
    nodes = np.asarray(e.reference_path, float)
    far = [p for p in nodes if np.hypot(*(p - s)[[0, 2]]) > 1.5]
    v = (far[0] if far else nodes[-1]) - s
    rel = (math.atan2(-v[0], -v[2]) - quaternion_to_heading(e.start_rotation) + math.pi) % (2 * math.pi) - math.pi
    if abs(rel) > math.radians(135):
        return "back"
    if abs(rel) <= math.radians(30):
        return "straight"
    return "left" if rel > 0 else "right"


def turn_word(text: str) -> str:
    tokens = tokenize(text)[:8]
    return next((w for w in WORDS[:3] if w in tokens), "none")


def probe(episodes) -> dict:
    joint = Counter((turn_word(e.instruction_text), first_leg(e)) for e in episodes)
    n = sum(joint.values())
    by_class = Counter(c for (_, c), k in joint.items() for _ in range(k))
    none_best = max(CLASSES, key=lambda c: joint[("none", c)])
    read = sum(k for (w, c), k in joint.items() if READ.get(w, none_best) == c)
    p = {wc: k / n for wc, k in joint.items()}
    pw = {w: sum(k for (ww, _), k in joint.items() if ww == w) / n for w in WORDS}
    pc = {c: by_class[c] / n for c in CLASSES}
    mi = sum(v * math.log2(v / (pw[w] * pc[c])) for (w, c), v in p.items() if v > 0)
    h = -sum(v * math.log2(v) for v in pc.values() if v > 0)
    return {
        "episodes": n,
        "joint": {w: {c: joint[(w, c)] for c in CLASSES} for w in WORDS},
        "accuracy_reading_the_word": read / n,
        "accuracy_without_it": max(by_class.values()) / n,
        "mutual_information_bits": mi,
        "entropy_of_the_first_leg_bits": h,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--splits", nargs="+", default=["train", "val_unseen"])
    args = ap.parse_args()
    out = {}
    for split in args.splits:
        path = args.data / split / f"{split}.json.gz"
        if not path.exists():
            sys.exit(f"{path}: no such split file")
        out[split] = probe(load_split(path)[0])
        r = out[split]
        print(
            f"{split}: {r['episodes']} episodes; first leg read from the first turn word {r['accuracy_reading_the_word']:.3f}, "
            f"without it {r['accuracy_without_it']:.3f}; I = {r['mutual_information_bits']:.2f} of "
            f"{r['entropy_of_the_first_leg_bits']:.2f} bits"
        )
    atomic_write(args.out, json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
