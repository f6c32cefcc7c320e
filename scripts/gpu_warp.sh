#!/bin/bash
# The lockstep issue's GPU measurements, on a machine whose PYTHONPATH holds this checkout and
# the packages of ../shared/gpu/pack.sh and scripts/pack_gpu.sh (DEVELOPERS.md, "A GPU run"):
#   scripts/gpu_warp.sh OUT bench       the amortized FD gradient at B = 1, 8, 16, 50 (compiles first)
#   scripts/gpu_warp.sh OUT eval [N] [FIRST_SEED] [B] [WORKERS]
#                                        the guided-warp row, N episodes, lockstep B, in WORKERS processes
set -u -o pipefail
out=$1; what=$2
mkdir -p "$out"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$out/gpu.txt"
case "$what" in
  bench)
    python benchmarks/sim_batch.py --engine warp --device cuda:0 --batches 1 8 16 50 --repeats 3 2>&1 \
      | grep -v "WARNING\|^Module\|^Warp" | tee "$out/sim_batch.txt" ;;
  eval)
    n=${3:-50}; first=${4:-10000000100}; b=${5:-25}; w=${6:-2}
    t0=$(date +%s)
    python -m eval.cli eval --methods guided-warp --episodes "$n" --first-seed "$first" \
      --last-k 1 --final-steps 1 --sim-device cuda:0 --lockstep "$b" --workers "$w" --out "$out/eval" 2>&1 \
      | grep -v "WARNING\|it/s\|ep/s" | tee "$out/eval.txt"
    echo "wall $(( $(date +%s) - t0 )) s, start to table" | tee -a "$out/eval.txt" ;;
esac
