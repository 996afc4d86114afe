#!/usr/bin/env bash
# Train the three learned DMC experts one after another, at the lowest CPU priority, one torch
# thread. Resumable: run it again and each task continues from runs/dmc_experts/<task>/
# (a finished task returns at once). Logs: runs/dmc_experts/<domain>_<task>.log
#   nohup bash scripts/train_dmc_experts.sh > runs/dmc_experts/chain.out 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=${MUJOCO_GL:-egl} PYTHONPATH=src OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
PY=${PYTHON:-.venv/bin/python}
mkdir -p runs/dmc_experts
for spec in walker/stand:300000 finger/spin:500000 walker/walk:1000000; do
    task=${spec%%:*}; steps=${spec##*:}
    nice -n 19 "$PY" scripts/train_dmc_expert.py --task "$task" --steps "$steps" \
        >> "runs/dmc_experts/${task/\//_}.log" 2>&1
done
