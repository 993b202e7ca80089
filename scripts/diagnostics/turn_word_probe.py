"""Can BG-CMA's policy learn to read the first turn word, and how many updates does it take at a learning rate?

A diagnostic of the waypoint agents' training on benchmark v2. One decision, in isolation: the policy
(:class:`tinav.agent.policy.WaypointCMA`, untrained, its BiLSTM over the frozen MiniLM token features) reads a
real train instruction and scores four candidates at 0°, +90°, -90° and 180° (jittered by 0.2 rad, in a random
order, with random RGB and depth features that carry nothing); the label is the candidate of the reference path's
first leg (``scripts/diagnostics/first_turn_probe.py``'s classes). Reading the first turn word gives about 0.69 on these
episodes, not reading it about 0.30. Batches of 160 decisions (the online loop's 16 envs × 10 steps), AdamW at each
``--lrs``, gradient norm clipped at 5 as in ``tinav.train``; the accuracy on 500 held-out instructions every
``--every`` updates goes to the JSON.

Usage: python scripts/diagnostics/turn_word_probe.py DATA OUT.json [--lrs 1e-4 1e-3] [--updates 600 300] [--every 50]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from first_turn_probe import CLASSES, first_leg  # noqa: E402

from tinav.agent.agents import batch_text  # noqa: E402
from tinav.agent.policy import WaypointCMA  # noqa: E402
from tinav.agent.text import MiniLM  # noqa: E402
from tinav.data.episodes import load_split  # noqa: E402
from tinav.io import atomic_write  # noqa: E402

ANGLES = np.array([0.0, math.pi / 2, -math.pi / 2, math.pi])  # straight, left, right, back (CLASSES' order)
TRAIN, TEST = 2500, 500


def curve(feats, labels, lr: float, updates: int, every: int, seed: int = 0) -> list[dict]:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    policy = WaypointCMA()
    opt = torch.optim.AdamW(policy.parameters(), lr=lr)

    def logits(idx):
        text, mask = batch_text({i: feats[i] for i in idx}, idx)
        b = len(idx)
        order = np.stack([rng.permutation(4) for _ in range(b)])
        heading = torch.from_numpy(ANGLES[order] + rng.normal(0, 0.2, (b, 4))).float()
        v = policy.candidates(torch.randn(b, 4, 256), torch.randn(b, 4, 128), heading)
        every = torch.ones(b, 4, dtype=torch.bool)
        out, _, _ = policy(policy.text(text, mask), mask, v, every, torch.zeros(b), torch.zeros(b, 256), torch.zeros(b))
        return out, torch.from_numpy(np.argmax(order == labels[idx][:, None], axis=1))

    test = np.arange(TRAIN, TRAIN + TEST)
    points, t0 = [], time.time()
    for u in range(updates + 1):
        if u % every == 0:
            with torch.no_grad():
                out, y = logits(test)
            points.append({"updates": u, "accuracy": float((out.argmax(-1) == y).float().mean()), "seconds": round(time.time() - t0, 1)})
            print(f"lr {lr:g}: {u} updates, held-out accuracy {points[-1]['accuracy']:.3f}", flush=True)
        if u == updates:
            break
        out, y = logits(rng.choice(TRAIN, 160))
        loss = torch.nn.functional.cross_entropy(out, y)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 5.0)
        opt.step()
    return points


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--lrs", type=float, nargs="+", default=[1e-4, 1e-3])
    ap.add_argument("--updates", type=int, nargs="+", default=[600, 300])
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if len(args.updates) != len(args.lrs):
        sys.exit("--updates: give one count per --lrs value")
    path = args.data / "train" / "train.json.gz"
    if not path.exists():
        sys.exit(f"{path}: no train split")
    torch.set_num_threads(args.threads)
    episodes = load_split(path)[0][: TRAIN + TEST]
    feats = MiniLM().tokens_many([e.instruction_text for e in episodes])
    labels = np.array([CLASSES.index(first_leg(e)) for e in episodes])
    out = {"episodes": {"train": TRAIN, "held_out": TEST}, "batch": 160, "curves": {}}
    for lr, n in zip(args.lrs, args.updates):
        out["curves"][f"{lr:g}"] = curve(feats, labels, lr, n, args.every)
    atomic_write(args.out, json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
