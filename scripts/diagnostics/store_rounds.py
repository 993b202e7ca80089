"""Per collection round of a feature store: episode length, step-cap share and the oracle's STOP labels.

``python scripts/diagnostics/store_rounds.py STORE OUT.json``. A DAgger round whose rollouts wander shows long episodes, many
STOP labels before an episode's last frame (the policy passed the goal without stopping) and, once the policy
never stops, every episode at the 500-step cap. The label shares show a drift toward turning: the share of
TURN labels, and how often the oracle says "turn" (the same way, or back) right after an executed turn.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from tinav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from tinav.agent.registry import MAX_LOW_LEVEL_STEPS
from tinav.agent.store import FeatureStore
from tinav.io import atomic_write


def main(store: Path, out: Path) -> None:
    data = FeatureStore(store, json.loads((store / "meta.json").read_text())).load()
    rows = []
    for r in sorted(set(data.round.tolist())):
        ks = np.flatnonzero(data.round == r)
        labels = [data.oracle[data.start[k] : data.start[k] + data.length[k]] for k in ks]
        mid = np.array([(o[:-1] == 0).sum() for o in labels])
        oracle = np.concatenate(labels).astype(np.int64)
        # The stored previous action is the executed one, shifted by one (0: the episode's first frame).
        prev = np.concatenate([data.prev[data.start[k] : data.start[k] + data.length[k]] for k in ks]).astype(np.int64) - 1
        after_turn = np.isin(prev, (TURN_LEFT, TURN_RIGHT))
        turn_label = np.isin(oracle, (TURN_LEFT, TURN_RIGHT))
        rows.append(
            {
                "round": r,
                "episodes": len(ks),
                "frames_per_episode": round(float(data.length[ks].mean()), 1),
                "at_step_cap": round(float(np.mean(data.length[ks] >= MAX_LOW_LEVEL_STEPS)), 3),
                "stop_labels_per_episode": round(float(np.mean([(o == 0).sum() for o in labels])), 2),
                "stop_labels_before_the_end_per_episode": round(float(mid.mean()), 2),
                "episodes_with_a_stop_label_before_the_end": round(float(np.mean(mid > 0)), 3),
                "label_share": {
                    name: round(float(np.mean(oracle == a)), 3)
                    for name, a in (("STOP", STOP), ("MOVE_FORWARD", MOVE_FORWARD), ("TURN_LEFT", TURN_LEFT), ("TURN_RIGHT", TURN_RIGHT))
                },
                "executed_turn_share": round(float(after_turn.mean()), 3),
                "turn_label_after_a_turn": round(float(turn_label[after_turn].mean()), 3),
                "opposite_turn_label_after_a_turn": round(
                    float(np.mean(turn_label[after_turn] & (oracle[after_turn] != prev[after_turn]))), 3
                ),
            }
        )
    atomic_write(out, json.dumps({"store": str(store), "rounds": rows}, indent=1) + "\n")
    print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit("usage: python scripts/diagnostics/store_rounds.py STORE OUT.json")
    main(Path(sys.argv[1]), Path(sys.argv[2]))
