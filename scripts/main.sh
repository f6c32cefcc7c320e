#!/usr/bin/env bash
# The main job on a fresh machine: install into .venv, then evaluate base, sample-and-rank and
# learned-model guidance over 50 episodes on the shipped checkpoints and print the table. Every
# version comes from requirements.lock; the episodes run 10 to a batch in each of 2 processes
# (--lockstep 10: the same seeds and, up to a batch's rounding, the same episodes as one at a time, in
# about two thirds of the time; RESULTS.md, "Lockstep").
# Extra arguments go to `diffsim-guide eval` (e.g. --episodes 10, --dynamics mujoco).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh test     # again only when requirements.lock or pyproject.toml changed
source .venv/bin/activate
out=runs/eval
[ -e "$out/episodes.jsonl" ] && resume=--resume || resume=
diffsim-guide eval --episodes 50 --workers 2 --lockstep 10 --out "$out" $resume "$@"
