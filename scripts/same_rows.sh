#!/usr/bin/env bash
# Are the shipped agents' per-episode eval rows the same at this checkout and at an earlier commit? (The ERG issue:
# BG-CMA's code path must not change, so that its three v2 seeds stay the baseline.) Each agent of AGENTS is
# evaluated on the val_unseen split of the `tiny` and `small` presets (generated once into $SETS), at BASE (checked out
# into a worktree) and here, and its rows compared field by field; the verdicts go to $OUT/summary.json.
# Usage: [BASE=0fbc981] [AGENTS="bg-cma-r2r graph-cma-r2r"] bash scripts/same_rows.sh
set -euo pipefail
PY=${PY:-.venv/bin/python}
case $PY in /*) ;; *) PY=$PWD/$PY ;; esac  # an absolute path (the base commit runs from its worktree), not resolved: the venv is a link
BASE=${BASE:-0fbc981}
AGENTS=${AGENTS:-bg-cma-r2r graph-cma-r2r}
SETS=${SETS:-/tmp/tinav_same_rows}
OUT=${OUT:-results/diagnostics/same_rows}
wt=/tmp/tinav_base_$BASE
test -d "$wt" || git worktree add -f "$wt" "$BASE" > /dev/null
test -e "$wt/tinav/envs" || ln -s ../envs "$wt/tinav/envs"
test -e "$wt/tinav/kernels" || ln -s ../kernels "$wt/tinav/kernels"
mkdir -p "$SETS" "$OUT"
for preset in tiny small; do
  test -f "$SETS/$preset/tinav_dataset.json" || $PY -m tinav.data generate --out "$SETS/$preset" --preset $preset --force > /dev/null
  for agent in $AGENTS; do
    (cd "$wt" && PYTHONPATH="$wt" "$PY" -m tinav.eval --data "$SETS/$preset" --split val_unseen --agent "$agent" \
      --out "$SETS/${agent}_${preset}_base.json" --threads 1 > /dev/null)
    $PY -m tinav.eval --data "$SETS/$preset" --split val_unseen --agent "$agent" --out "$SETS/${agent}_${preset}_here.json" \
      --threads 1 > /dev/null
  done
done
$PY - "$SETS" "$OUT/summary.json" "$BASE" "$(git rev-parse HEAD)" $AGENTS <<'EOF'
import json, sys
sets, out, base, here, agents = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5:]
summary = {"base": base, "here": here, "split": "val_unseen", "agents": {}}
for agent in agents:
    for preset in ("tiny", "small"):
        a = json.load(open(f"{sets}/{agent}_{preset}_base.json"))["episodes"]
        b = json.load(open(f"{sets}/{agent}_{preset}_here.json"))["episodes"]
        same = a == b
        summary["agents"][f"{agent} on {preset}"] = {"episodes": len(a), "identical_rows": same, "differing": sum(x != y for x, y in zip(a, b))}
json.dump(summary, open(out + ".tmp", "w"), indent=1)
import os; os.replace(out + ".tmp", out)
print(json.dumps(summary, indent=1))
EOF
