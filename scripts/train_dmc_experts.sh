#!/usr/bin/env bash
# Train the learned DMC experts one after another, at the lowest CPU priority, one torch
# thread; each task's --steps is its TRAIN_STEPS entry (crobo/envs/dmc_experts.py), at action
# repeat 2. Resumable: run it again and each task continues from runs/dmc_experts/<task>/
# (a finished task returns at once). Logs: runs/dmc_experts/<domain>_<task>.log
# Each run exports its best actor to runs/dmc_experts/candidates/, not over the shipped expert
# (a half-trained actor at repeat 2 can beat a shipped repeat-1 expert at repeat 2 and still be
# worse at what the shipped one is used for): score a candidate on held-out seeds
# (scripts/score_dmc_experts.py --root runs/dmc_experts/candidates); adding --promote ships it
# into src/crobo/assets/experts/ once it reaches its target there (docs/bc_dmc.md, "Experts").
#   nohup bash scripts/train_dmc_experts.sh > runs/dmc_experts/chain.out 2>&1 &
#   bash scripts/train_dmc_experts.sh walker/stand finger/spin walker/walk   # only these
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=${MUJOCO_GL:-egl} PYTHONPATH=src OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
PY=${PYTHON:-.venv/bin/python}
mkdir -p runs/dmc_experts
# The paper's three learned experts (reacher/easy is scripted), then cheetah/run: optional, the
# official eval_run.sh's fifth task, not among the paper's nine; it takes hours (1M steps), so it
# comes last (stopping the chain there loses none of the others), and naming tasks skips it.
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(walker/stand finger/spin walker/walk cheetah/run)
for task in "${tasks[@]}"; do
    nice -n 19 "$PY" scripts/train_dmc_expert.py --task "$task" \
        --export-root runs/dmc_experts/candidates >> "runs/dmc_experts/${task/\//_}.log" 2>&1
done
