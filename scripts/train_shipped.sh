#!/usr/bin/env bash
# The exact commands that produced the shipped checkpoints, run from the project root on this
# project's 2-core CPU (no GPU could be started in these sessions), from data/can_arrays.npz
# (`diffsim-guide arrays` of data/can_multimodal.hdf5). Usage: bash scripts/train_shipped.sh
set -euo pipefail
export OMP_NUM_THREADS=2
diffsim-guide train-policy --data data/can_arrays.npz --out checkpoints/policy.pt --denoiser mlp --mlp-hidden 512 \
  --steps 60000 --sampler ddpm --device cpu --seed 0
diffsim-guide train-wm --data data/can_arrays.npz --out checkpoints/wm.pt --hidden 256 --layers 3 --loss rollout \
  --steps 8000 --device cpu --seed 0
diffsim-guide train-wm --data data/can_arrays.npz --out checkpoints/wm_onestep.pt --hidden 256 --layers 3 --loss one-step \
  --steps 8000 --device cpu --seed 0
