# Sourced by the r2r training scripts: the interpreter, the dataset, the frozen encoders every r2r run shares
# (scripts/waypoint_training.sh encoders or restore makes them) and one thread per run, two runs on the 2 cores.
set -euo pipefail
PY=${PY:-.venv/bin/python}
DATA=${DATA:-DATA_r2r}
ENC=${ENC:-runs/encoders}
P=$ENC/predictor/waypoint_predictor.pt
R=$ENC/rgb/rgb_encoder.pt
T="--threads 1"
