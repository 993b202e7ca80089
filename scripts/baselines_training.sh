#!/usr/bin/env bash
# The two baselines of the paper's Table 1 that came last (the SASRA and Waypoint Models issue): one `default` run each,
# side by side on the 2 cores (--threads 1), then their val_unseen evals. They use the waypoint runs' frozen encoders
# (`bash scripts/waypoint_training.sh restore` copies the committed ones).
# Usage: bash scripts/baselines_training.sh [step...]   (steps: train eval eval_follower logs analysis extend; SPLIT=val_seen for eval)
# A run cut off (a session's end) continues with the same command plus RESUME=1.
source "$(dirname "$0")/encoders.sh"
# Its run folders and result files are benchmark v1's: refuse another benchmark rather than overwrite them.
[ "$BENCH" = r2r ] || { echo "$0: BENCH=$BENCH: this script writes benchmark v1 (r2r) runs and results only" >&2; exit 2; }

run() {  # run MODEL OUT
  local resume=${RESUME:+--resume}
  $PY -m tinav.train --model "$1" --data "$DATA" --out "$2" --preset default --predictor $P --rgb-encoder $R $T $resume
}

step_train() { run sasra runs/sasra_store > runs/sasra_store.out 2>&1 & run waypoint-models runs/wpn > runs/wpn.out 2>&1 & wait; }

step_eval() {  # val_unseen (SPLIT=val_seen: the other split); eval_follower: WPN with the low-level follower too
  local split=${SPLIT:-val_unseen}
  $PY -m tinav.eval --data "$DATA" --split $split --checkpoint runs/sasra_store/best.pt --name sasra \
    --out "results/r2r/$split/sasra_s0.json" --num-envs 16 $T &
  $PY -m tinav.eval --data "$DATA" --split $split --checkpoint runs/wpn/best.pt --name waypoint-models \
    --out "results/r2r/$split/waypoint-models_s0.json" --num-envs 16 $T &
  wait
}

step_eval_follower() {
  $PY -m tinav.eval --data "$DATA" --split val_unseen --checkpoint runs/wpn/best.pt --waypoint-follower \
    --name "waypoint-models (low-level follower)" --out "results/r2r/val_unseen/waypoint-models, follower_s0.json" --num-envs 16 $T
}

step_analysis() {  # WPN's follower against its straight moves, and WPN against BG-CMA, episode by episode
  local A=results/analysis
  $PY -m tinav.analysis compare results/r2r/val_unseen --base waypoint-models --other "waypoint-models (low-level follower)" \
    --data "$DATA" --out $A/wpn_follower_vs_straight.json
  $PY -m tinav.analysis compare results/r2r/val_unseen --base "bg-cma (frozen encoders)" --other waypoint-models \
    --data "$DATA" --out $A/wpn_vs_bgcma.json
  # SASRA's four DAgger iterations against its first two (the preset had two; their eval is in
  # results/diagnostics/r2r_store_iterations), and its store's rounds
  $PY -m tinav.analysis compare results --base "sasra (2 DAgger iterations)" --other sasra --data "$DATA" \
    --out $A/sasra_vs_2_iterations.json
  $PY -m tinav.analysis compare results --base "sasra (2 DAgger iterations)" --other sasra --data "$DATA" \
    --skip-first 100 --out $A/sasra_vs_2_iterations_held_out.json  # the episodes the selection did not see
  $PY scripts/diagnostics/store_rounds.py runs/sasra_store/store results/diagnostics/r2r_store_iterations/sasra_store_rounds.json
  $PY -m tinav.analysis readme $A --readme docs/benchmark_v1.md
  $PY -m tinav.results results/r2r --readme docs/benchmark_v1.md
}

step_extend() {  # a diagnostic of the plateau: WPN resumed past its preset's 20 epochs to 30, in a copy (runs/wpn_ext)
  if [ ! -e runs/wpn_ext/last.pt ]; then mkdir -p runs/wpn_ext && cp runs/wpn/{last.pt,best.pt,log.jsonl} runs/wpn_ext/; fi
  $PY -m tinav.train --model waypoint-models --data "$DATA" --out runs/wpn_ext --preset default --predictor $P --rgb-encoder $R \
    $T --resume --epochs 30
  local D=results/diagnostics/r2r_wpn_extension
  mkdir -p $D
  cp runs/wpn_ext/log.jsonl $D/wpn_30_epochs_log.jsonl
  cp runs/wpn_ext/curve.png $D/wpn_30_epochs_curve.png
  $PY -m tinav.eval --data "$DATA" --split val_unseen --checkpoint runs/wpn_ext/best.pt --name "waypoint-models (30 epochs)" \
    --out "$D/waypoint-models, 30 epochs_s0.json" --num-envs 16 $T
  local A=results/analysis  # on the whole split, and on the episodes after the 500 that the selection saw
  $PY -m tinav.analysis compare results --base waypoint-models --other "waypoint-models (30 epochs)" --data "$DATA" \
    --out $A/wpn_30_vs_20_epochs.json
  $PY -m tinav.analysis compare results --base waypoint-models --other "waypoint-models (30 epochs)" --data "$DATA" \
    --skip-first 500 --out $A/wpn_30_vs_20_epochs_held_out.json
  $PY -m tinav.analysis readme $A --readme docs/benchmark_v1.md
}

step_logs() {  # the training logs and curves into results/training/ (runs/ does not outlive a session)
  mkdir -p results/training
  cp runs/sasra_store/log.jsonl results/training/sasra_store_log.jsonl
  cp runs/sasra_store/curve.png results/training/sasra_store_curve.png
  cp runs/wpn/log.jsonl results/training/wpn_frozen_log.jsonl
  cp runs/wpn/curve.png results/training/wpn_frozen_curve.png
}

for s in "${@:-train eval logs}"; do "step_${s//-/_}"; done
