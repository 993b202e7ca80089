#!/usr/bin/env bash
# The r2r experiments behind the README's results tables, in order. Each line can be run on its own;
# on this 2-core machine the training lines were run two or three at a time with --threads 1.
# Usage: bash scripts/r2r_experiments.sh [step...]   (steps: data train-baselines eval-baselines train-graph eval-graph table)
set -euo pipefail
PY=${PY:-.venv/bin/python}
DATA=${DATA:-DATA_r2r}
P=runs/bgcma_default/predictor/waypoint_predictor.pt
T="--threads 1"

step_data() { $PY -m tinav.data generate --out "$DATA" --preset r2r; }

step_train_baselines() {
  $PY -m tinav.train --model bg-cma --data "$DATA" --out runs/bgcma_default --preset default $T   # pretrains $P first
  $PY -m tinav.train --model cma --data "$DATA" --out runs/cma_default --preset default --predictor $P $T
  $PY -m tinav.train --model bg-cma --data "$DATA" --out runs/bgcma_noinstr_default --preset default --ablate-instruction --predictor $P $T
}

ev() {  # ev NAME SPLIT ARGS...: one eval JSON under results/r2r/SPLIT/
  local name=$1 split=$2; shift 2
  $PY -m tinav.eval --data "$DATA" --split "$split" --out "results/r2r/$split/$name.json" --name "$name" "$@" $T
}

step_eval_baselines() {
  for split in val_unseen val_seen; do
    ev random "$split" --agent random --predictor $P
    ev forward "$split" --agent forward --predictor $P
    ev expert "$split" --agent expert --predictor $P
    ev bg-cma "$split" --checkpoint runs/bgcma_default/best.pt
    ev cma "$split" --checkpoint runs/cma_default/best.pt
  done
  ev "random (low-level)" val_unseen --agent random --level low
  ev "forward (low-level)" val_unseen --agent forward --level low
  ev "expert (low-level)" val_unseen --agent expert --level low
  ev "bg-cma, no instruction" val_unseen --checkpoint runs/bgcma_noinstr_default/best.pt
}

step_table() { $PY -m tinav.results results/r2r --readme README.md; }

for s in "${@:-data train-baselines eval-baselines table}"; do "step_${s//-/_}"; done
