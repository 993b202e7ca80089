#!/usr/bin/env bash
# The r2r experiments behind the README's results tables, in order. Each line can be run on its own;
# on this 2-core machine the training lines were run two or three at a time with --threads 1.
# Usage: bash scripts/r2r_experiments.sh [step...]   (steps: data train-baselines eval-baselines train-graph eval-graph analysis table quick)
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
  # graph-cma runs after the GCN init fix (commit "ERG: He initialisation ..."); runs/graphcma_inert_s0 is the
  # seed-0 run before it, whose ERG output was ~0 (kept as an ablation row).
  $PY -m tinav.train --model bg-cma --seed 1 --data "$DATA" --out runs/bgcma_default_s1 --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --data "$DATA" --out runs/graphcma_default --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --seed 1 --data "$DATA" --out runs/graphcma_default_s1 --preset default --predictor $P $T
  for m in cma+erg law law+erg; do
    $PY -m tinav.train --model "$m" --data "$DATA" --out "runs/${m}_default" --preset default --predictor $P $T
  done
  $PY -m tinav.train --model graph-cma --lambda-g 0 --data "$DATA" --out runs/graphcma_no_lg --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --detector oracle --data "$DATA" --out runs/graphcma_oracle --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --no-label-embedding --data "$DATA" --out runs/graphcma_onehot --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --ablate-instruction --data "$DATA" --out runs/graphcma_noinstr --preset default --predictor $P $T
  # second seeds of the ablations
  $PY -m tinav.train --model graph-cma --lambda-g 0 --seed 1 --data "$DATA" --out runs/graphcma_no_lg_s1 --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --detector oracle --seed 1 --data "$DATA" --out runs/graphcma_oracle_s1 --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --no-label-embedding --seed 1 --data "$DATA" --out runs/graphcma_onehot_s1 --preset default --predictor $P $T
  $PY -m tinav.train --model graph-cma --ablate-instruction --seed 1 --data "$DATA" --out runs/graphcma_noinstr_s1 --preset default --predictor $P $T
}

step_eval_graph() {
  for split in val_unseen val_seen; do
    ev bg-cma "$split" bg-cma_s1 --checkpoint runs/bgcma_default_s1/best.pt
    ev graph-cma "$split" graph-cma_s0 --checkpoint runs/graphcma_default/best.pt
    ev graph-cma "$split" graph-cma_s1 --checkpoint runs/graphcma_default_s1/best.pt
    ev law "$split" law --checkpoint runs/law_default/best.pt --num-envs 32
  done
  ev "graph-cma, inert ERG (before the init fix)" val_unseen "graph-cma, inert ERG" --checkpoint runs/graphcma_inert_s0/best.pt
  for m in cma+erg law+erg; do
    ev "$m" val_unseen "$m" --checkpoint "runs/${m}_default/best.pt" --num-envs 32
  done
  ev "graph-cma, no L_G" val_unseen "graph-cma, no L_G" --checkpoint runs/graphcma_no_lg/best.pt
  ev "graph-cma, oracle detector" val_unseen "graph-cma, oracle detector" --checkpoint runs/graphcma_oracle/best.pt
  ev "graph-cma, one-hot O" val_unseen "graph-cma, one-hot O" --checkpoint runs/graphcma_onehot/best.pt
  ev "graph-cma, no instruction" val_unseen "graph-cma, no instruction" --checkpoint runs/graphcma_noinstr/best.pt
  ev "graph-cma, no L_G" val_unseen "graph-cma, no L_G_s1" --checkpoint runs/graphcma_no_lg_s1/best.pt
  ev "graph-cma, oracle detector" val_unseen "graph-cma, oracle detector_s1" --checkpoint runs/graphcma_oracle_s1/best.pt
  ev "graph-cma, one-hot O" val_unseen "graph-cma, one-hot O_s1" --checkpoint runs/graphcma_onehot_s1/best.pt
  ev "graph-cma, no instruction" val_unseen "graph-cma, no instruction_s1" --checkpoint runs/graphcma_noinstr_s1/best.pt
}

step_analysis() {
  A=results/analysis
  $PY -m tinav.analysis compare results/r2r/val_unseen --base bg-cma --other graph-cma --data "$DATA" --out $A/graph-cma_vs_bg-cma.json
  $PY -m tinav.analysis compare results/r2r/val_unseen --base bg-cma --other "graph-cma, inert ERG (before the init fix)" --data "$DATA" --out $A/inert_vs_bg-cma.json
  $PY -m tinav.analysis compare results/r2r/val_unseen --base cma --other cma+erg --data "$DATA" --out $A/cma+erg_vs_cma.json
  $PY -m tinav.analysis compare results/r2r/val_unseen --base bg-cma --other "bg-cma, no instruction" --data "$DATA" --out $A/noinstr_vs_bg-cma.json
  $PY -m tinav.analysis compare results/r2r/val_unseen --base graph-cma --other "graph-cma, no L_G" --data "$DATA" --out $A/no_lg_vs_graph-cma.json
  $PY -m tinav.analysis compare results/r2r/val_unseen --base bg-cma --other "graph-cma, no L_G" --data "$DATA" --out $A/no_lg_vs_bg-cma.json
  $PY -m tinav.analysis compare results/r2r/val_unseen --base graph-cma --other "graph-cma, oracle detector" --data "$DATA" --out $A/oracle_vs_graph-cma.json
  $PY -m tinav.analysis compare results/r2r/val_unseen --base graph-cma --other "graph-cma, one-hot O" --data "$DATA" --out $A/onehot_vs_graph-cma.json
  $PY -m tinav.analysis compare results/r2r/val_unseen --base graph-cma --other "graph-cma, no instruction" --data "$DATA" --out $A/graph-noinstr_vs_graph-cma.json
  $PY -m tinav.analysis compare results/r2r/val_unseen --base law --other law+erg --data "$DATA" --out $A/law+erg_vs_law.json
  at() { $PY -m tinav.analysis attention --checkpoint "$1" --name "$2" --data "$DATA" --episodes 100 --out "$A/$3.json" $T; }
  at runs/bgcma_default/best.pt "bg-cma (seed 0)" attention_bg-cma_s0
  at runs/bgcma_default_s1/best.pt "bg-cma (seed 1)" attention_bg-cma_s1
  at runs/graphcma_default/best.pt "graph-cma (seed 0)" attention_graph-cma_s0
  at runs/graphcma_default_s1/best.pt "graph-cma (seed 1)" attention_graph-cma_s1
  at runs/graphcma_inert_s0/best.pt "graph-cma, inert ERG" attention_inert
  at runs/graphcma_onehot/best.pt "graph-cma, one-hot O" attention_onehot
  at runs/graphcma_no_lg/best.pt "graph-cma, no L_G" attention_no_lg
  at runs/graphcma_oracle/best.pt "graph-cma, oracle detector" attention_oracle
  $PY -m tinav.analysis readme $A --readme docs/benchmark_v1.md
}

step_table() { $PY -m tinav.results results/r2r --readme docs/benchmark_v1.md; }

step_quick() {
  # The quick variants: every model's --preset quick run on the small dataset, and its losses per epoch. A change that
  # must not alter behaviour (a refactor) gives the same numbers before and after, on the same seeds.
  local D=${QUICK_DATA:-DATA} O=${QUICK_OUT:-runs/quick}
  test -f "$D/tinav_dataset.json" || $PY -m tinav.data generate --out "$D" --preset small --force
  $PY -m tinav.train --model bg-cma --data "$D" --out "$O/bg-cma" --preset quick $T >/dev/null
  for m in graph-cma cma law cma+erg law+erg; do
    $PY -m tinav.train --model "$m" --data "$D" --out "$O/$m" --preset quick --predictor "$O/bg-cma/predictor/waypoint_predictor.pt" $T >/dev/null
  done
  for m in bg-cma graph-cma cma law cma+erg law+erg; do
    $PY -c 'import json, sys; print(sys.argv[1], [(r["loss"], r.get("loss_g")) for r in map(json.loads, open(sys.argv[2]))])' "$m" "$O/$m/log.jsonl"
  done
}

for s in "${@:-data train-baselines eval-baselines table}"; do "step_${s//-/_}"; done
