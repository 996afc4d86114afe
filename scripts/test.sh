#!/usr/bin/env bash
# Set up (if needed), lint, and run the tests. Default: the quick CPU suite (not slow). --all adds slow tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check src tests benchmarks scripts
.venv/bin/ruff format --check --quiet src tests benchmarks scripts
export MUJOCO_GL=${MUJOCO_GL:-egl}
marker=(-m "not slow")
if [ "${1:-}" = "--all" ]; then marker=(); shift; fi
exec .venv/bin/python -m pytest -q --durations=15 "${marker[@]}" "$@"
