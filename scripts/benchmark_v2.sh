#!/usr/bin/env bash
# Benchmark v2 (issue 14): the r2r preset generated whole, its statistics, the expert on every split, the blind
# baselines on val_unseen and the bound by house size; the README's v2 tables come from these files.
# Usage: bash scripts/benchmark_v2.sh [step...]   (steps: data stats replay blind waypoint headings size
# tables; default: all, in order)
# Two steps at a time fit the 2 cores: `stats` and `replay` were run side by side, then `blind` and `size`.
set -euo pipefail
PY=${PY:-.venv/bin/python}
DATA=${DATA:-DATA_r2r_v2}
OUT=results/r2r_v2

step_data() {  # the whole preset; its JSON line (with the wall seconds) goes to $OUT/generate.json
  mkdir -p "$OUT"
  $PY -m tinav.data generate --out "$DATA" --preset r2r > "$OUT/generate.json.tmp"
  mv "$OUT/generate.json.tmp" "$OUT/generate.json"
}

step_stats() {  # the README data tables: val_unseen and val_select whole (visibility, blind bound); every split's paths
  $PY -m tinav.data stats "$DATA" --splits val_unseen val_select --json --readme docs/dataset.md > "$OUT/stats.json.tmp"
  mv "$OUT/stats.json.tmp" "$OUT/stats.json"
  $PY -m tinav.data stats "$DATA" --no-visibility --blind-starts 0 --json --readme docs/dataset.md --section data-splits \
    > "$OUT/stats_splits.json.tmp"
  mv "$OUT/stats_splits.json.tmp" "$OUT/stats_splits.json"
}

step_replay() {  # the expert's ground-truth actions replayed in tinav/VLNCE-v0, every split with goals
  for split in val_unseen val_select val_seen train; do
    $PY -m tinav.data replay "$DATA" --split "$split" > "$OUT/replay_$split.json.tmp"
    mv "$OUT/replay_$split.json.tmp" "$OUT/replay_$split.json"
  done
}

step_blind() {  # random, forward and the expert (shortest-path follower), low level, on val_unseen (SPLIT=val_seen for that split; action statistics from train)
  local split=${SPLIT:-val_unseen}
  for a in random forward expert; do
    $PY -m tinav.eval --data "$DATA" --split "$split" --agent $a --level low --name "$a (low-level)" \
      --out "$OUT/$split/$a (low-level).json" --threads 1
  done
}

step_waypoint() {  # expert, random and forward at the waypoint level, over benchmark v2's frozen predictor
  # (BENCH=r2r_v2 bash scripts/waypoint_training.sh encoders makes it; restore copies the committed one)
  local P=${PREDICTOR:-runs/encoders_r2r_v2/predictor/waypoint_predictor.pt} split=${SPLIT:-val_unseen}
  for a in expert random forward; do
    $PY -m tinav.eval --data "$DATA" --split "$split" --agent $a --level waypoint --predictor "$P" --name $a \
      --out "$OUT/$split/$a.json" --threads 1
  done
}

step_headings() {  # the low-level forward from every start turned by 0, 15, ..., 345 degrees (val_unseen): its
  # expected SR at a uniformly random heading, VLN-CE's hand-crafted agent, without the noise of one heading per path
  local split=${SPLIT:-val_unseen} dir="results/diagnostics/forward_headings/${SPLIT:-val_unseen}" k
  mkdir -p "$dir"
  for k in $(seq 0 23); do
    [ -e "$dir/forward_turns_$k.json" ] && continue
    $PY -m tinav.eval --data "$DATA" --split "$split" --agent forward --level low --forward-turns "$k" \
      --name "forward (low-level, $k right turns)" --out "$dir/forward_turns_$k.json" --num-envs 32 --threads 1
  done
  $PY -m tinav.analysis headings "$dir" --data "$DATA" --split "$split" --out "$dir/summary.json" > /dev/null
}

step_size() { $PY scripts/blind_bound_by_size.py --houses 4 --starts 8; }

step_tables() {  # the README tables of the expert's replays and of the blind baselines
  $PY scripts/replay_table.py "$OUT" --readme docs/dataset.md --section replay-v2
  $PY -m tinav.results "$OUT/val_unseen" --readme README.md --section blind-v2
}

steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(data stats replay blind waypoint headings size tables)
for s in "${steps[@]}"; do "step_$s"; done
