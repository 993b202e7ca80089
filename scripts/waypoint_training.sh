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

only_v1() {  # benchmark v2's waypoint runs are the comparison's, named and queued by scripts/comparison_v2.sh
  if [ "$BENCH" = r2r_v2 ]; then
    echo "$0 $1: benchmark v2's runs are scripts/comparison_v2.sh's (bash scripts/comparison_v2.sh list)" >&2
    exit 2
  fi
}

step_train() {
  only_v1 train
  local resume=${RESUME:+--resume}
  $PY -m tinav.train --model bg-cma --data "$DATA" --out runs/bgcma_frozen$SUFFIX --preset default --predictor $P --rgb-encoder $R $T $resume &
  $PY -m tinav.train --model graph-cma --data "$DATA" --out runs/graphcma_frozen$SUFFIX --preset default --predictor $P --rgb-encoder $R $T $resume &
  wait
}

step_eval() {
  only_v1 eval
  for split in val_unseen val_seen; do
    $PY -m tinav.eval --data "$DATA" --split $split --checkpoint runs/bgcma_frozen$SUFFIX/best.pt --name "bg-cma (frozen encoders)" \
      --out "results/$BENCH/$split/bg-cma, frozen encoders_s0.json" $T &
    $PY -m tinav.eval --data "$DATA" --split $split --checkpoint runs/graphcma_frozen$SUFFIX/best.pt --name "graph-cma (frozen encoders)" \
      --out "results/$BENCH/$split/graph-cma, frozen encoders_s0.json" $T &
    wait
  done
}

step_bench() {
  # The loop's speed on this commit and on the commit before the training issue, back to back, ROUNDS times (default
  # 2; this host's speed moves run to run, so read each round's pair). Both read the same houses and episodes: the
  # `small` dataset the old commit generates (OLD_DATA, made when missing), relabelled with this commit's format
  # version for this one (the format added val_select and a version number in between; the train split, which the
  # bench reads, is read the same). The old commit is checked out into a worktree with its kernels and envs linked in.
  # OUT names the results' folder, PROFILE=0 leaves the profile out.
  local O N m r old=${OLD:-d4637d6} wt out=${OUT:-results/bench/back_to_back/same_houses}
  wt=/tmp/tinav_bench_$old
  test -d $wt || git worktree add -f $wt "$old"
  test -e $wt/tinav/envs || ln -s ../envs $wt/tinav/envs
  test -e $wt/tinav/kernels || ln -s ../kernels $wt/tinav/kernels
  O=${OLD_DATA:-/tmp/small_$old}
  test -d "$O" || (cd $wt && PYTHONPATH=$wt "$OLDPWD/$PY" -m tinav.data generate --out "$O" --preset small)
  O=$(realpath "$O") N=$O.relabelled
  rm -rf "$N" && cp -r "$O" "$N"
  $PY -c "import gzip, json, pathlib, sys; from tinav.data.episodes import FORMAT_VERSION as V
d = pathlib.Path(sys.argv[1]); m = json.loads((d / 'tinav_dataset.json').read_text()); m['version'] = V
(d / 'tinav_dataset.json').write_text(json.dumps(m))
for f in d.glob('*/*.json.gz'):
    if f.parent.name != 'scenes' and not f.name.endswith('_gt.json.gz'):
        s = json.load(gzip.open(f)); s['format_version'] = V; json.dump(s, gzip.open(f, 'wt'))" "$N"
  mkdir -p $out
  for r in $(seq "${ROUNDS:-2}"); do
    for m in bg-cma graph-cma; do
      # from inside the worktree, so that its tinav is the one imported
      (cd $wt && PYTHONPATH=$wt "$OLDPWD/$PY" -m tinav.bench train --data "$O" --models $m --no-epoch --chunks 9 --json \
        --out "$OLDPWD/$out/train_${m}_before_$r.json")
      $PY -m tinav.bench train --data "$N" --models $m --no-epoch --chunks 9 --json --out "$out/train_${m}_after_$r.json"
    done
  done
  [ "${PROFILE:-1}" = 0 ] && return
  for m in bg-cma graph-cma; do  # where this commit's decision goes
    $PY -m tinav.bench train --data "$N" --models $m --no-epoch --chunks 9 --json --profile --out "$out/train_${m}_profile.json"
  done
}

steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(encoders train eval)
for s in "${steps[@]}"; do "step_${s//-/_}"; done
