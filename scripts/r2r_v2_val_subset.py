"""Generate only the val_unseen and val_select splits of the v2 ``r2r`` preset (its houses, seeds and paths).

Every house's trajectories are seeded by (dataset seed, split, house), so these episodes are the
full preset's val_unseen and val_select episodes (paths, experts and texts; only the vocabulary,
and so the token ids, differ). Used to measure the acceptance numbers when the full preset takes
too long to generate.

Usage::

    python scripts/r2r_v2_val_subset.py OUT
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

from tinav.data.generate import PRESETS, generate_dataset

if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python scripts/r2r_v2_val_subset.py OUT")
    full = PRESETS["r2r"]
    keep = {"val_unseen", "val_select"}
    preset = dataclasses.replace(full, trajectories={k: (v if k in keep else 0) for k, v in full.trajectories.items()})
    t = time.time()
    summary = generate_dataset(Path(sys.argv[1]), preset, 0)
    print(json.dumps({"out": sys.argv[1], "episodes": summary, "seconds": round(time.time() - t, 1)}))
