#!/usr/bin/env bash
# Idempotent set-up on a fresh machine: a .venv beside the repo with CPU torch and crobo (all extras).
# torch 2.13.0 first: an open range with no torch installed would pull a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
stamp=.venv/.crobo-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    .venv/bin/python -m pip install -q --disable-pip-version-check "torch==2.13.0" 2>&1 | grep -v "is ignored: it is neither" || true
    .venv/bin/python -m pip install -q --disable-pip-version-check -e ".[all,dev]" 2>&1 | grep -v "is ignored: it is neither" || true
    .venv/bin/python -c "import torch, crobo" && touch "$stamp"
fi
