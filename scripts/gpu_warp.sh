#!/bin/bash
# The lockstep issue's GPU measurements, on a machine whose PYTHONPATH holds this checkout and
# the packages of ../shared/gpu/pack.sh and scripts/pack_gpu.sh (DEVELOPERS.md, "A GPU run"):
#   scripts/gpu_warp.sh OUT bench [ARGS]        the amortized FD gradient at B = 1, 8, 16, 50 (compiles first);
#                                                ARGS go to benchmarks/sim_batch.py (e.g. --prune-parked)
#   scripts/gpu_warp.sh OUT determinism [ARGS]   where the engine's rollouts differ (benchmarks/warp_determinism.py)
#   scripts/gpu_warp.sh OUT eval [N] [FIRST_SEED] [B] [WORKERS] [ARGS]
#                                                the guided-warp row, N episodes, lockstep B, in WORKERS processes;
#                                                ARGS go to diffsim-guide eval (e.g. --sim-prune-parked)
#   scripts/gpu_warp.sh OUT adjoint              the Warp adjoint per gradient at B = 1, 8, 16, 50 and its tape's memory
#                                                (needs the differentiable build packed in place of mujoco-warp 3.11:
#                                                 DEVELOPERS.md, "A GPU run")
#   scripts/gpu_warp.sh OUT eval-adjoint [N] [FIRST_SEED] [B] [WORKERS]
#                                                guided-learned+warp on the adjoint, as on the CPU (final step and
#                                                do-no-harm by the simulator), N episodes, lockstep B
set -u -o pipefail
out=$1; what=$2; shift 2
mkdir -p "$out"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$out/gpu.txt"
quiet() { grep -v "WARNING\|^Module\|^Warp\|it/s\|ep/s\|warnings.warn"; }
case "$what" in
  bench)
    python benchmarks/sim_batch.py --engine warp --device cuda:0 --batches 1 8 16 50 --repeats 3 "$@" 2>&1 \
      | quiet | tee -a "$out/sim_batch.txt" ;;
  determinism)
    python benchmarks/warp_determinism.py --device cuda:0 "$@" 2>&1 | quiet | tee -a "$out/determinism.txt" ;;
  eval)
    n=${1:-50}; first=${2:-10000000100}; b=${3:-25}; w=${4:-2}; shift $(( $# < 4 ? $# : 4 ))
    t0=$(date +%s)
    python -m eval.cli eval --methods guided-warp --episodes "$n" --first-seed "$first" \
      --last-k 1 --final-steps 1 --sim-device cuda:0 --lockstep "$b" --workers "$w" --out "$out/eval" "$@" 2>&1 \
      | quiet | tee "$out/eval.txt"
    echo "wall $(( $(date +%s) - t0 )) s, start to table" | tee -a "$out/eval.txt" ;;
  adjoint)
    python benchmarks/warp_adjoint.py --device cuda:0 --batches 1 8 16 50 --check "$@" 2>&1 | quiet | tee -a "$out/warp_adjoint.txt" ;;
  eval-adjoint)
    n=${1:-50}; first=${2:-10000000200}; b=${3:-25}; w=${4:-2}; shift $(( $# < 4 ? $# : 4 ))
    t0=$(date +%s)
    python -m eval.cli eval --methods guided-learned+warp --final-steps 1 --episodes "$n" --first-seed "$first" \
      --sim-device cuda:0 --lockstep "$b" --workers "$w" --out "$out/eval_adjoint" "$@" 2>&1 | quiet | tee "$out/eval_adjoint.txt"
    echo "wall $(( $(date +%s) - t0 )) s, start to table" | tee -a "$out/eval_adjoint.txt" ;;
  *) echo "unknown measurement '$what': bench, determinism, eval, adjoint or eval-adjoint" >&2; exit 2 ;;
esac
