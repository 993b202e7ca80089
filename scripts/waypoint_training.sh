#!/usr/bin/env bash
# The waypoint agents' training at the published recipe (the training issue): the frozen encoders once per dataset, then
# one BG-CMA and one Graph-CMA run of the `default` preset, two at a time on the 2 cores, and their val_unseen evals.
# Usage: [BENCH=r2r_v2] bash scripts/waypoint_training.sh [step...]   (steps: encoders restore train eval bench)
# A run cut off (a session's end) continues exactly with the same command plus --resume.
source "$(dirname "$0")/encoders.sh"

step_encoders() {
  # The waypoint predictor (with the depth CNN) and the RGB CNN, pretrained once on the train houses; their val_unseen
  # metrics are copied to results/.
  $PY -m tinav.agent.pretrain --data "$DATA" --out "$ENC/predictor" --poses-per-house 100 --epochs 12 $T &
  $PY -m tinav.agent.pretrain_rgb --data "$DATA" --out "$ENC/rgb" --poses-per-house 200 --eval-poses-per-house 60 --epochs 10 $T &
  wait
  mkdir -p "results/encoders/$BENCH"
  cp "$ENC/predictor/metrics.json" "results/waypoints/${BENCH}_frozen.json"
  cp "$ENC/rgb/metrics.json" "results/pretrain/rgb_${BENCH}_frozen.json"
  cp "$P" "$R" "results/encoders/$BENCH/"
}

step_restore() {
  # The committed copies of the encoders that the r2r runs use (results/encoders/r2r/), instead of pretraining again.
  mkdir -p "$ENC/predictor" "$ENC/rgb"
  cp "results/encoders/$BENCH/waypoint_predictor.pt" "$P"
  cp "results/encoders/$BENCH/rgb_encoder.pt" "$R"
}

step_train() {
  local resume=${RESUME:+--resume}
  $PY -m tinav.train --model bg-cma --data "$DATA" --out runs/bgcma_frozen$SUFFIX --preset default --predictor $P --rgb-encoder $R $T $resume &
  $PY -m tinav.train --model graph-cma --data "$DATA" --out runs/graphcma_frozen$SUFFIX --preset default --predictor $P --rgb-encoder $R $T $resume &
  wait
}

step_eval() {
  for split in val_unseen val_seen; do
    $PY -m tinav.eval --data "$DATA" --split $split --checkpoint runs/bgcma_frozen$SUFFIX/best.pt --name "bg-cma (frozen encoders)" \
      --out "results/$BENCH/$split/bg-cma, frozen encoders_s0.json" $T &
    $PY -m tinav.eval --data "$DATA" --split $split --checkpoint runs/graphcma_frozen$SUFFIX/best.pt --name "graph-cma (frozen encoders)" \
      --out "results/$BENCH/$split/graph-cma, frozen encoders_s0.json" $T &
    wait
  done
}

step_bench() {
  # The loop's speed on this commit and on the commit before the training issue, back to back (BENCH_DATA: the small
  # dataset). The old commit is checked out into a worktree with the kernels and envs linked in.
  local D old=${OLD:-d4637d6} wt=/tmp/tinav_bench_old
  D=$(realpath "${BENCH_DATA:-DATA}")
  test -d $wt || { git worktree add -f $wt "$old" && ln -s ../envs $wt/tinav/envs && ln -s ../kernels $wt/tinav/kernels; }
  for m in bg-cma graph-cma; do
    # from inside the worktree, so that its tinav is the one imported
    (cd $wt && PYTHONPATH=$wt "$OLDPWD/$PY" -m tinav.bench train --data "$D" --models $m --no-epoch --chunks 9 --json \
      --out "$OLDPWD/results/bench/back_to_back/train_${m}_before.json")
    $PY -m tinav.bench train --data "$D" --models $m --no-epoch --chunks 9 --json --profile \
      --out "results/bench/back_to_back/train_${m}_after.json"
  done
}

steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(encoders train eval)
for s in "${steps[@]}"; do "step_${s//-/_}"; done
