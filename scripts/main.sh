#!/usr/bin/env bash
# The main job on a fresh machine: install into .venv, then evaluate base, sample-and-rank,
# learned-model guidance and learned-model guidance judged by the simulator at contact over 50
# episodes on the shipped checkpoints, and print one table (RESULTS.md, "The main table"). Every
# version comes from requirements.lock; the episodes run 10 to a batch in each of 2 processes
# (--lockstep 10; RESULTS.md, "Lockstep"). The judged row is a run of its own (its final steps
# differ: none, where the learned row takes 5), merged into the table by scripts/merge_runs.py.
# Extra arguments go to both runs of `diffsim-guide eval` (e.g. --episodes 10); an interrupted
# job continues where it stopped when run again.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh test     # again only when requirements.lock or pyproject.toml changed
source .venv/bin/activate
resume() { if [ -e "$1/episodes.jsonl" ] || [ -e "$1/episodes.jsonl.gz" ]; then echo --resume; fi; }
diffsim-guide eval --episodes 50 --workers 2 --lockstep 10 --out runs/eval $(resume runs/eval) "$@"
diffsim-guide eval --methods guided-learned+mujoco --final-steps 0 --judge-samples 4 --judge-during contact \
  --sim-threads 1 --episodes 50 --workers 2 --lockstep 10 --out runs/eval_judged $(resume runs/eval_judged) "$@"
python scripts/merge_runs.py runs/main runs/eval runs/eval_judged:judged
echo "the table: runs/main/table.md (the runs: runs/eval, runs/eval_judged)"
