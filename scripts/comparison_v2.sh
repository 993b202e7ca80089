#!/usr/bin/env bash
# The paper's comparison on benchmark v2 (the comparison issue): every run of Tables 1 and 3 and of the ablations, at
# the `default` presets, `best.pt` picked on val_select, each evaluated on all of val_seen and val_unseen. Two runs at a
# time on the 2 cores (--threads 1), each at most about 2 hours, so that a pair finishes inside one working session.
# Usage: bash scripts/comparison_v2.sh list                 the runs, and which have their evals committed
#        bash scripts/comparison_v2.sh pair RUN [RUN]       train side by side, then evaluate both and copy their logs
#        bash scripts/comparison_v2.sh queue RUN...           one after the other: train, evaluate, copy the logs
#        bash scripts/comparison_v2.sh train RUN... | eval RUN... | logs RUN... | attention RUN...
#        bash scripts/comparison_v2.sh compare              the paired comparisons whose evals exist
#        bash scripts/comparison_v2.sh tables               every README table of the comparison, from the committed JSON
# A pair cut off (a session's end) continues with RESUME=1 and the same command. It needs the v2 encoders
# (BENCH=r2r_v2 bash scripts/waypoint_training.sh restore).
BENCH=r2r_v2
source "$(dirname "$0")/encoders.sh"

# RUN -> "model|seed|name|train flags|eval flags"; the run folder is runs/RUN_r2r_v2, the eval JSON
# results/r2r_v2/SPLIT/<name, with " (" as ", " and no ")">_s<seed>.json, the log results/training/RUN_r2r_v2_*, a
# waypoint agent's attention results/analysis_v2/attention_<name, with " (", ", " and " " as "_", no ")">_s<seed>.json.
declare -A SPEC=(
  # The default recipe (frozen encoders, AdamW at 1e-3 with the cosine to 1e-4, chosen on val_select): Table 1's rows.
  [bgcma]="bg-cma|0|bg-cma||"
  [bgcma_s1]="bg-cma|1|bg-cma||"
  [bgcma_s2]="bg-cma|2|bg-cma||"
  [graphcma]="graph-cma|0|graph-cma||"
  [graphcma_s1]="graph-cma|1|graph-cma||"
  [graphcma_s2]="graph-cma|2|graph-cma||"
  # The ERG issue: Graph-CMA with the ERG's fixed design (tinav.agent.erg.ERGDesign's defaults; the rows above are
  # its legacy design), and graph-cma+ (object evidence per candidate, beyond the paper).
  [graphcma_fixed]="graph-cma|0|graph-cma (fixed ERG)||"
  [graphcma_fixed_s1]="graph-cma|1|graph-cma (fixed ERG)||"
  [graphcma_fixed_s2]="graph-cma|2|graph-cma (fixed ERG)||"
  [graphcmaplus]="graph-cma+|0|graph-cma+||"
  [graphcmaplus_s1]="graph-cma+|1|graph-cma+||"
  [graphcmaplus_s2]="graph-cma+|2|graph-cma+||"
  # graph-cma+ with the auxiliary grounding loss on Ô (the ERG issue's optional item), W = 1.
  [graphcmaplus_ground]="graph-cma+|0|graph-cma+ (grounding loss)|--grounding-loss 1.0|"
  # The ablations.
  [bgcma_noinstr]="bg-cma|0|bg-cma (no instruction)|--ablate-instruction|"
  [bgcma_finetune]="bg-cma|0|bg-cma (fine-tuned RGB)|--finetune-rgb|"
  [graphcma_noinstr]="graph-cma|0|graph-cma (no instruction)|--ablate-instruction|"
  [graphcma_nolg]="graph-cma|0|graph-cma (no L_G)|--lambda-g 0|"
  [graphcma_onehot]="graph-cma|0|graph-cma (one-hot O)|--no-label-embedding|"
  [graphcma_oracle]="graph-cma|0|graph-cma (oracle detector)|--detector oracle|"
  [graphcma_finetune]="graph-cma|0|graph-cma (fine-tuned RGB)|--finetune-rgb|"
  # Table 3's low-level pairs and the other Table 1 baselines (the low-level models train over the feature store,
  # their default loop).
  [cma_store]="cma|0|cma||"
  [law_store]="law|0|law||"
  [cmaerg_store]="cma+erg|0|cma+erg||"
  [lawerg_store]="law+erg|0|law+erg||"
  [cma_store_s1]="cma|1|cma||"
  [cmaerg_store_s1]="cma+erg|1|cma+erg||"
  [sasra_store]="sasra|0|sasra||--num-envs 16"
  [wpn]="waypoint-models|0|waypoint-models||--num-envs 16"
  # The constant lr of 1e-3, against which the cosine was chosen (BG-CMA, with and without the instruction).
  [bgcma_constant]="bg-cma|0|bg-cma (constant lr)|--lr-schedule constant|"
  [bgcma_noinstr_constant]="bg-cma|0|bg-cma (no instruction, constant lr)|--ablate-instruction --lr-schedule constant|"
)
ORDER="bgcma graphcma bgcma_noinstr bgcma_s1 graphcma_s1 bgcma_s2 graphcma_s2 graphcma_noinstr graphcma_nolg graphcma_onehot
graphcma_oracle graphcma_finetune bgcma_finetune cma_store law_store cmaerg_store lawerg_store sasra_store wpn bgcma_constant
bgcma_noinstr_constant cma_store_s1 cmaerg_store_s1 graphcma_fixed graphcmaplus graphcma_fixed_s1 graphcma_fixed_s2 graphcmaplus_s1
graphcmaplus_s2 graphcmaplus_ground"
# The paired comparisons: "file|base|other" (other - base), each on val_unseen and val_seen where both have evals; the
# file is results/analysis_v2/<file>_<split>.json. Every seed of each is paired with the same seed of the other.
PAIRS="graphcma_vs_bgcma|bg-cma|graph-cma
fixed_vs_bgcma|bg-cma|graph-cma (fixed ERG)
fixed_vs_graphcma|graph-cma|graph-cma (fixed ERG)
plus_vs_bgcma|bg-cma|graph-cma+
plus_vs_fixed|graph-cma (fixed ERG)|graph-cma+
ground_vs_plus|graph-cma+|graph-cma+ (grounding loss)
bgcma_vs_no_instruction|bg-cma (no instruction)|bg-cma
graphcma_vs_no_instruction|graph-cma (no instruction)|graph-cma
nolg_vs_graphcma|graph-cma|graph-cma (no L_G)
nolg_vs_bgcma|bg-cma|graph-cma (no L_G)
onehot_vs_graphcma|graph-cma|graph-cma (one-hot O)
oracle_vs_graphcma|graph-cma|graph-cma (oracle detector)
finetune_vs_graphcma|graph-cma|graph-cma (fine-tuned RGB)
bgcma_finetune_vs_bgcma|bg-cma|bg-cma (fine-tuned RGB)
law_vs_cma|cma|law
sasra_vs_cma|cma|sasra
cmaerg_vs_cma|cma|cma+erg
lawerg_vs_law|law|law+erg
wpn_vs_bgcma|bg-cma|waypoint-models
bgcma_cosine_vs_constant|bg-cma (constant lr)|bg-cma
bgcma_constant_vs_no_instruction|bg-cma (no instruction, constant lr)|bg-cma (constant lr)"

evaluated() {  # evaluated NAME SPLIT: whether an eval of that row name exists in the split's folder
  local stem=${1// (/, }
  compgen -G "results/$BENCH/$2/${stem%)}_s*.json" > /dev/null || test -e "results/$BENCH/$2/${stem%)}.json"
}

field() {  # field RUN K: the K-th (1-based) field of RUN's spec
  [ -n "${SPEC[$1]+x}" ] || { echo "$0: unknown run '$1' (bash $0 list)" >&2; exit 2; }
  echo "${SPEC[$1]}" | cut -d'|' -f"$2"
}
result() {  # result RUN SPLIT: its eval JSON
  local name
  name=$(field "$1" 3)
  name=${name// (/, }
  echo "results/$BENCH/$2/${name%)}_s$(field "$1" 2).json"
}

state() {  # state RUN: evaluated, or how many epochs its run folder has logged (a run cut off resumes with RESUME=1)
  local log="runs/${1}_r2r_v2/log.jsonl"
  if [ -e "$(result "$1" val_unseen)" ]; then echo evaluated
  elif [ -s "$log" ]; then echo "$(wc -l < "$log") epochs logged"
  else echo -; fi
}

train() {  # train RUN: one run, its progress in runs/RUN_r2r_v2.out
  local resume=${RESUME:+--resume}
  # shellcheck disable=SC2046  # the flags split into words
  $PY -m tinav.train --model "$(field "$1" 1)" --seed "$(field "$1" 2)" --data "$DATA" --out "runs/${1}_r2r_v2" \
    --preset default --predictor $P --rgb-encoder $R $T $resume $(field "$1" 4) > "runs/${1}_r2r_v2.out" 2>&1
}

evaluate() {  # evaluate RUN: best.pt on all of val_unseen and val_seen, one split after the other
  local split
  for split in val_unseen val_seen; do
    # shellcheck disable=SC2046
    $PY -m tinav.eval --data "$DATA" --split $split --checkpoint "runs/${1}_r2r_v2/best.pt" --name "$(field "$1" 3)" \
      --out "$(result "$1" $split)" $T $(field "$1" 5) || return 1
  done
}

logs() {  # logs RUN: its training log and curve into results/training/ (runs/ does not outlive a session)
  mkdir -p results/training
  cp "runs/${1}_r2r_v2/log.jsonl" "results/training/${1}_r2r_v2_log.jsonl"
  cp "runs/${1}_r2r_v2/curve.png" "results/training/${1}_r2r_v2_curve.png"
}

attention() {  # attention RUN: how selective a waypoint agent's attention is, on the first 200 val_unseen episodes
  local name seed slug
  case $(field "$1" 1) in bg-cma | graph-cma | graph-cma+) ;; *) echo "attention: $1 is not a waypoint agent, skipped"; return 0 ;; esac
  name=$(field "$1" 3)
  seed=$(field "$1" 2)
  slug=${name// (/_}
  slug=${slug//, /_}
  slug=${slug// /_}
  $PY -m tinav.analysis attention --checkpoint "runs/${1}_r2r_v2/best.pt" --data "$DATA" --name "$name (seed $seed)" \
    --out "results/analysis_v2/attention_${slug%)}_s$seed.json" $T > /dev/null
}

compare() {  # every pair of PAIRS whose two rows have evals, on both splits
  local file base other split
  while IFS='|' read -r file base other; do
    for split in val_unseen val_seen; do
      evaluated "$base" $split && evaluated "$other" $split || continue
      $PY -m tinav.analysis compare "results/$BENCH/$split" --base "$base" --other "$other" --data "$DATA" \
        --split $split --out "results/analysis_v2/${file}_$split.json" > /dev/null || return 1
      echo "results/analysis_v2/${file}_$split.json"
    done
  done <<< "$PAIRS"
}

tables() {  # the comparison's README tables, from the committed JSON
  local r curves=()
  for r in $ORDER; do
    if [ -e "results/training/${r}_r2r_v2_log.jsonl" ]; then curves+=("results/training/${r}_r2r_v2_log.jsonl"); fi
  done
  $PY -m tinav.results results/$BENCH/val_unseen --readme README.md --section blind-v2 > /dev/null
  $PY -m tinav.results results/$BENCH/val_seen --readme docs/results.md --section results-v2-seen > /dev/null
  $PY -m tinav.analysis curves "${curves[@]}" --out results/analysis_v2/curves.json --readme docs/training.md > /dev/null
  $PY -m tinav.analysis readme results/analysis_v2 --readme docs/results.md --section analysis-v2 > /dev/null
  $PY -m tinav.analysis readme results/analysis_v2 --readme docs/erg.md --section erg-v2 --files 'fixed_vs_bgcma_*' \
    'fixed_vs_graphcma_*' 'plus_vs_*' 'ground_vs_*' 'attention_graph-cma_fixed*' 'attention_graph-cma+*' > /dev/null
  echo "README.md (blind-v2), docs/results.md (results-v2-seen, analysis-v2), docs/erg.md (erg-v2) and docs/training.md (curves) rewritten"
}

cmd=${1:-list}
shift || true
for r in "$@"; do field "$r" 1 > /dev/null; done  # every name checked before any work starts
case $cmd in
  list)
    for r in $ORDER; do
      printf '%-20s %-16s seed %s  %-44s %s\n' "$r" "$(field $r 1)" "$(field $r 2)" "$(field $r 3)" "$(state $r)"
    done ;;
  pair)
    [ $# -ge 1 ] && [ $# -le 2 ] || { echo "$0: pair takes one or two runs" >&2; exit 2; }
    for r in "$@"; do train "$r" & done
    wait
    for r in "$@"; do evaluate "$r" & done
    wait
    for r in "$@"; do logs "$r" && attention "$r"; done ;;
  queue) for r in "$@"; do train "$r" && evaluate "$r" && logs "$r" && attention "$r" || exit 1; done ;;
  train) for r in "$@"; do train "$r" & done; wait ;;
  eval) for r in "$@"; do evaluate "$r" & done; wait ;;
  logs) for r in "$@"; do logs "$r"; done ;;
  attention) for r in "$@"; do attention "$r" || exit 1; done ;;
  compare) compare ;;
  tables) tables ;;
  *) echo "$0: unknown command '$cmd' (list, pair, queue, train, eval, logs, attention, compare, tables)" >&2; exit 2 ;;
esac
