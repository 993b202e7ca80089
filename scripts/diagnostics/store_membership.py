"""Success of an eval's episodes, split by whether a run's feature store holds them.

The low-level training issue's underfitting probe: ``python scripts/diagnostics/store_membership.py STORE EVAL.json OUT.json``.
An agent that memorised its store would succeed far more often on the episodes it trained on than on the others of
the same (seen) houses.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from tinav.io import atomic_write


def main(store: Path, eval_json: Path, out: Path) -> None:
    index = json.loads((store / "index.json").read_text())
    shards = index["shards"] if isinstance(index, dict) else index
    stored: dict[int, set[int]] = {}
    for shard in shards:
        ids = np.load(store / shard["name"] / "episodes.npy")[:, 0]
        stored.setdefault(int(shard["round"]), set()).update(int(i) for i in ids)
    every = set().union(*stored.values())
    rows = json.loads(eval_json.read_text())["episodes"]

    def group(keep) -> dict:
        picked = [r["success"] for r in rows if keep(r["episode_id"])]
        return {"episodes": len(picked), "success": float(np.mean(picked)) if picked else None}

    doc = {
        "store": str(store),
        "eval": str(eval_json),
        "all": group(lambda i: True),
        "teacher_forced_round": group(lambda i: i in stored.get(0, set())),
        "any_round": group(lambda i: i in every),
        "never_stored": group(lambda i: i not in every),
    }
    atomic_write(out, json.dumps(doc, indent=1) + "\n")
    print(json.dumps(doc))


if __name__ == "__main__":
    if len(sys.argv) != 4:
        raise SystemExit("usage: python scripts/diagnostics/store_membership.py STORE EVAL.json OUT.json")
    main(*(Path(a) for a in sys.argv[1:]))
