# Sourced by the r2r training scripts: the interpreter, the dataset, the frozen encoders every r2r run shares
# (scripts/waypoint_training.sh encoders or restore makes them) and one thread per run, two runs on the 2 cores.
set -euo pipefail
PY=${PY:-.venv/bin/python}
# BENCH names the benchmark: r2r (v1, the default) or r2r_v2. Its dataset is DATA_$BENCH, its encoders live under
# runs/encoders (v1) or runs/encoders_$BENCH, and the results it writes are named by it. THREADS=2 gives one run
# alone both cores (a session with time for one run, not two).
BENCH=${BENCH:-r2r}
DATA=${DATA:-DATA_$BENCH}
if [ "$BENCH" = r2r ]; then SUFFIX=""; else SUFFIX="_$BENCH"; fi
ENC=${ENC:-runs/encoders$SUFFIX}
P=$ENC/predictor/waypoint_predictor.pt
R=$ENC/rgb/rgb_encoder.pt
T="--threads ${THREADS:-1}"
