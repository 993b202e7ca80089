#!/usr/bin/env bash
# The low-level agents' training over a feature store (the low-level training issue): VLN-CE's recipe, teacher forcing
# then DAgger, at the `default` store preset, two runs at a time on the 2 cores, and their val_unseen evals. They share
# the waypoint runs' frozen encoders (`bash scripts/waypoint_training.sh restore` copies the committed ones).
# Usage: bash scripts/lowlevel_training.sh [step...]   (steps: train erg eval eval_erg)
# A run cut off (a session's end) continues with the same command plus RESUME=1: the store keeps its finished shards.
set -euo pipefail
PY=${PY:-.venv/bin/python}
DATA=${DATA:-DATA_r2r}
ENC=${ENC:-runs/encoders}
P=$ENC/predictor/waypoint_predictor.pt
R=$ENC/rgb/rgb_encoder.pt
T="--threads 1"

run() {  # run MODEL OUT
  local resume=${RESUME:+--resume}
  $PY -m tinav.train --model "$1" --data "$DATA" --out "$2" --preset default --predictor $P --rgb-encoder $R $T $resume
}

step_train() { run cma runs/cma_store & run law runs/law_store & wait; }
step_erg() { run cma+erg runs/cmaerg_store & run law+erg runs/lawerg_store & wait; }

evals() {  # evals NAME:RUN ...
  local split=val_unseen pair name dir
  for pair in "$@"; do
    name=${pair%%:*} dir=${pair#*:}
    $PY -m tinav.eval --data "$DATA" --split $split --checkpoint "$dir/best.pt" --name "$name (store)" \
      --out "results/r2r/$split/$name, store_s0.json" $T &
  done
  wait
}

step_eval() { evals cma:runs/cma_store law:runs/law_store; }
step_eval_erg() { evals cma+erg:runs/cmaerg_store law+erg:runs/lawerg_store; }

for s in "${@:-train eval}"; do
  for t in $s; do "step_$t"; done
done
