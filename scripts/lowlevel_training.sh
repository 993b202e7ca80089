#!/usr/bin/env bash
# The low-level agents' training over a feature store (the low-level training issue): VLN-CE's recipe, teacher forcing
# then DAgger, at the `default` store preset, two runs at a time on the 2 cores, and their val_unseen evals. They share
# the waypoint runs' frozen encoders (`bash scripts/waypoint_training.sh restore` copies the committed ones).
# Usage: bash scripts/lowlevel_training.sh [step...]   (steps: bench train erg eval eval_erg logs logs_erg probe last collapse probe_prev margins rounds analysis)
# A run cut off (a session's end) continues with the same command plus RESUME=1: the store keeps its finished shards.
source "$(dirname "$0")/encoders.sh"
# Its run folders and result files are benchmark v1's: refuse another benchmark rather than overwrite them.
[ "$BENCH" = r2r ] || { echo "$0: BENCH=$BENCH: this script writes benchmark v1 (r2r) runs and results only" >&2; exit 2; }

run() {  # run MODEL OUT
  local resume=${RESUME:+--resume}
  $PY -m tinav.train --model "$1" --data "$DATA" --out "$2" --preset default --predictor $P --rgb-encoder $R $T $resume
}

step_bench() {  # the store's collection and training rates, on a quiet machine (nothing else running)
  local m
  for m in cma cma+erg; do
    $PY -m tinav.bench train --data "$DATA" --models $m --no-epoch --predictor $P $T --json \
      --out "results/bench/train_${m/+/}_store_r2r.json"
  done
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

logs() {  # logs RUN ...: each run's training log and curve into results/training/ (runs/ does not outlive a session)
  local dir
  mkdir -p results/training
  for dir in "$@"; do
    cp "runs/$dir/log.jsonl" "results/training/${dir}_log.jsonl"
    cp "runs/$dir/curve.png" "results/training/${dir}_curve.png"
  done
}

step_probe() {  # underfitting or generalisation: each run's best.pt on the first 400 train episodes (seen houses)
  local m
  for m in cma law; do
    $PY -m tinav.eval --data "$DATA" --split train --episodes 400 --checkpoint "runs/${m}_store/best.pt" \
      --name "$m (store), train probe" --out "results/diagnostics/r2r_train/$m, store_s0.json" $T &
  done
  wait
  for m in cma law; do  # the probe's success on the episodes each store holds, against the others
    $PY scripts/diagnostics/store_membership.py "runs/${m}_store/store" "results/diagnostics/r2r_train/$m, store_s0.json" \
      "results/diagnostics/r2r_train/${m}_store_membership.json"
  done
}

step_last() {  # a diagnostic, not a selection: law's last epoch (after both DAgger rounds) on all of val_unseen
  $PY -m tinav.eval --data "$DATA" --split val_unseen --checkpoint runs/law_store/last.pt --name "law (store), last epoch" \
    --out "results/diagnostics/r2r_selection/law, store, last_s0.json" $T
}

step_analysis() {  # the store runs against the online loop's, episode by episode (bootstrap interval, sign test, step cap)
  local m A=results/analysis
  for m in cma law; do
    $PY -m tinav.analysis compare results/r2r/val_unseen --base "$m" --other "$m (store)" --data "$DATA" \
      --out "$A/${m}_store_vs_${m}.json"
  done
  # The default preset against the runs before it (DAgger base 0.5, two iterations; law's in-order oracle), kept in
  # results/diagnostics/r2r_store_dagger (the search is recursive).
  $PY -m tinav.analysis compare results --base "cma (store, p 0.5)" --other "cma (store)" --data "$DATA" \
    --out "$A/cma_store_vs_p0.5.json"
  $PY -m tinav.analysis compare results --base "law (store, p 0.5, in-order oracle)" --other "law (store)" --data "$DATA" \
    --out "$A/law_store_vs_p0.5.json"
  # Six DAgger iterations against the first four (the preset had four; the four-iteration evals are kept in
  # results/diagnostics/r2r_store_iterations).
  $PY -m tinav.analysis compare results --base "cma (store, 4 DAgger iterations)" --other "cma (store)" --data "$DATA" \
    --out "$A/cma_store_vs_4_iterations.json"
  $PY -m tinav.analysis compare results --base "cma (store, 4 DAgger iterations)" --other "cma (store)" --data "$DATA" \
    --skip-first 100 --out "$A/cma_store_vs_4_iterations_held_out.json"  # the episodes the selection did not see
  $PY -m tinav.analysis readme $A --readme docs/benchmark_v1.md
}

step_collapse() {  # a diagnostic: cma's last epoch (10, after the sixth DAgger iteration) on the selection episodes
  $PY -m tinav.eval --data "$DATA" --split val_unseen --episodes 100 --checkpoint runs/cma_store/last.pt \
    --name "cma (store), epoch 10, collapsed" --out "results/diagnostics/r2r_store_iterations/cma, store, epoch 10_s0.json" $T
}

step_probe_prev() {  # a diagnostic: epochs 9 and 10 of cma with the previous-action input held at "none"
  local D=results/diagnostics/r2r_store_iterations
  $PY scripts/diagnostics/prev_action_probe.py runs/cma_store/last.pt "$DATA" "$D/cma, store, epoch 10, no previous action_s0.json" \
    "cma (store), epoch 10, no previous action" &
  $PY scripts/diagnostics/prev_action_probe.py runs/cma_store/best.pt "$DATA" "$D/cma, store, epoch 9, no previous action_s0.json" \
    "cma (store), epoch 9, no previous action" &
  wait
}

step_margins() {  # a diagnostic: epochs 9 and 10 of cma on each other's states (close choices, the oracle's labels there)
  local D=results/diagnostics/r2r_store_iterations
  $PY scripts/diagnostics/action_margin_probe.py runs/cma_store/best.pt runs/cma_store/last.pt "$DATA" "$D/cma_action_margins_epoch9_vs_10.json" 30
  $PY scripts/diagnostics/action_margin_probe.py runs/cma_store/last.pt runs/cma_store/best.pt "$DATA" "$D/cma_action_margins_epoch10_vs_9.json" 30
}

step_rounds() {  # per collection round of each store: episode length, step-cap share, STOP and TURN labels
  local m
  for m in cma law; do
    $PY scripts/diagnostics/store_rounds.py "runs/${m}_store/store" "results/diagnostics/r2r_store_iterations/${m}_store_rounds.json"
  done
}

step_logs() { logs cma_store law_store; }
step_logs_erg() { logs cmaerg_store lawerg_store; }

for s in "${@:-train eval}"; do
  for t in $s; do "step_$t"; done
done
