"""Generate only some splits of the v2 ``r2r`` preset (its houses, seeds and paths).

Every house's trajectories are seeded by (dataset seed, split, house, count), so the splits made
here with the preset's counts are the full preset's episodes (paths, experts and texts; only the
vocabulary, and so the token ids, differ). Used to measure the acceptance numbers when the full
preset takes too long to generate.

Usage::

    python scripts/r2r_v2_val_subset.py OUT                       # val_unseen and val_select
    python scripts/r2r_v2_val_subset.py OUT --splits train --train 122   # a train sample
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from tinav.data.generate import PRESETS, generate_dataset

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--splits", nargs="+", default=["val_unseen", "val_select"])
    ap.add_argument("--train", type=int, default=None, help="train trajectories (default: the preset's)")
    args = ap.parse_args()
    full = PRESETS["r2r"]
    counts = {k: (v if k in args.splits else 0) for k, v in full.trajectories.items()}
    if args.train is not None and "train" in args.splits:
        counts["train"] = args.train
    t = time.time()
    summary = generate_dataset(args.out, dataclasses.replace(full, trajectories=counts), 0)
    print(json.dumps({"out": str(args.out), "episodes": summary, "seconds": round(time.time() - t, 1)}))
