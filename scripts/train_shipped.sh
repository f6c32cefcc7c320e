#!/usr/bin/env bash
# The exact commands that produced the shipped checkpoints (run from the project root).
# On this project they ran on one H100 through the device tool, from data/can_arrays.npz
# (made here by `diffsim-guide arrays` from data/can_multimodal.hdf5); `--device cpu` works too,
# slowly. Usage: bash scripts/train_shipped.sh [python]
set -euo pipefail
PY=${1:-python}
$PY -m diffsim_guide.cli train-policy --data data/can_arrays.npz --out checkpoints/policy.pt --steps 30000 --seed 0
$PY -m diffsim_guide.cli train-wm --data data/can_arrays.npz --out checkpoints/wm.pt --loss rollout --steps 20000 --seed 0
$PY -m diffsim_guide.cli train-wm --data data/can_arrays.npz --out checkpoints/wm_onestep.pt --loss one-step --steps 20000 --seed 0
