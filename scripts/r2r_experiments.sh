#!/usr/bin/env bash
# The r2r experiments behind the README's results tables, in order. Each line can be run on its own;
# on this 2-core machine the training lines were run two or three at a time with --threads 1.
# Usage: bash scripts/r2r_experiments.sh [step...]   (steps: data train-baselines eval-baselines train-graph eval-graph table)
# The committed results/r2r files were written with these commands (eval file names: NAME.json, or NAME_s0.json for
# the trained agents).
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

ev() {  # ev NAME SPLIT FILE ARGS...: one eval JSON, results/r2r/SPLIT/FILE.json
  local name=$1 split=$2 file=$3; shift 3
  $PY -m tinav.eval --data "$DATA" --split "$split" --out "results/r2r/$split/$file.json" --name "$name" "$@" $T
}

step_eval_baselines() {
  for split in val_unseen val_seen; do
    ev random "$split" random --agent random --predictor $P
    ev forward "$split" forward --agent forward --predictor $P
    ev expert "$split" expert --agent expert --predictor $P
    ev bg-cma "$split" bg-cma_s0 --checkpoint runs/bgcma_default/best.pt
    ev cma "$split" cma --checkpoint runs/cma_default/best.pt
  done
  for a in random forward expert; do
    ev "$a (low-level)" val_unseen "$a (low-level)" --agent $a --level low
  done
  ev "bg-cma, no instruction" val_unseen "bg-cma, no instruction" --checkpoint runs/bgcma_noinstr_default/best.pt
}

step_train_graph() {
  $PY -m tinav.train --model graph-cma --data "$DATA" --out runs/graphcma_default --preset default --predictor $P $T
  # Still to run: the second seeds, Table 3 and the ablations.
  $PY -m tinav.train --model bg-cma --seed 1 --data "$DATA" --out runs/bgcma_default_s1 --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --seed 1 --data "$DATA" --out runs/graphcma_default_s1 --preset default --predictor $P $T
  for m in law cma+erg law+erg; do
    $PY -m tinav.train --model "$m" --data "$DATA" --out "runs/${m}_default" --preset default --predictor $P $T
  done
  $PY -m tinav.train --model graph-cma --lambda-g 0 --data "$DATA" --out runs/graphcma_no_lg --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --no-label-embedding --data "$DATA" --out runs/graphcma_onehot --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --detector oracle --data "$DATA" --out runs/graphcma_oracle --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --ablate-instruction --data "$DATA" --out runs/graphcma_noinstr --preset default --predictor $P $T
}

step_eval_graph() {
  for split in val_unseen val_seen; do
    ev graph-cma "$split" graph-cma_s0 --checkpoint runs/graphcma_default/best.pt
  done
}

step_table() { $PY -m tinav.results results/r2r --readme README.md; }

for s in "${@:-data train-baselines eval-baselines table}"; do "step_${s//-/_}"; done
