#!/usr/bin/env bash
# Set up (if needed) and run the tests. Default: the quick CPU suite (not slow). --all adds slow tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
marker=(-m "not slow")
if [ "${1:-}" = "--all" ]; then marker=(); shift; fi
exec .venv/bin/python -m pytest -q "${marker[@]}" "$@"
