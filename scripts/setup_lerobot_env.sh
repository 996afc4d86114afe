#!/usr/bin/env bash
# A third environment, .venv-lerobot, with LeRobot 0.6.1 beside crobo (with its simulators, the
# `sim` extra) and the two plugins: plugins/lerobot_policy_crobo (policy type `crobo` for
# lerobot-train / lerobot-eval) and plugins/lerobot_env_crobo (env types `crobo_kitchen` and
# `crobo_dmc`), for the slow tests in tests/integrations/test_lerobot_*.py.
# lerobot imports torchvision, and PyPI's torchvision does not load beside the CPU torch 2.13.0 of
# .venv. lerobot 0.6.1 requires torch>=2.7,<2.12 and torchvision>=0.22,<0.27, so .venv-timm's
# torch 2.14.1 + torchvision 0.29.1 is refused (ResolutionImpossible); the pair is torch 2.9.1 +
# torchvision 0.24.1 from PyPI (a CUDA build, several GB; it runs on CPU), installed first and
# pinned again beside lerobot so pip keeps it. lerobot[training]: LeRobotDataset (datasets,
# pandas, pyarrow, PyAV, torchcodec) and lerobot-train's accelerate and wandb.
# lerobot 0.6.1 requires Python >= 3.12 (pip on 3.11 lists only 0.1.0 ... 0.4.4): PYTHON, else the
# first python3.13 / python3.12 that runs, else one of pyenv's. Idempotent; CROBO_LEROBOT_ENV
# picks another folder.
set -euo pipefail
cd "$(dirname "$0")/.."
new_enough() { "$1" -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; }
PY=${PYTHON:-}
if [ -z "$PY" ]; then
    for c in python3.13 python3.12 "$HOME"/.pyenv/versions/3.1[23]*/bin/python3; do
        if new_enough "$c"; then PY=$c; break; fi
    done
fi
if [ -z "$PY" ] || ! new_enough "$PY"; then
    echo "lerobot 0.6.1 needs Python >= 3.12; none found (set PYTHON=/path/to/python3.12)" >&2
    exit 1
fi
ENV=${CROBO_LEROBOT_ENV:-.venv-lerobot}
if [ ! -x "$ENV/bin/python" ]; then
    "$PY" -m venv "$ENV"
fi
echo '*' > "$ENV/.gitignore"  # keep the environment out of git without editing the repo's list
stamp=$ENV/.crobo-installed
plugin=plugins/lerobot_policy_crobo
envs=plugins/lerobot_env_crobo
newer() { for f in "$@"; do [ "$f" -nt "$stamp" ] && return 0; done; return 1; }
if [ ! -f "$stamp" ] || newer pyproject.toml "$plugin/pyproject.toml" "$envs/pyproject.toml" \
    scripts/setup_lerobot_env.sh; then
    pip=("$ENV/bin/python" -m pip install --disable-pip-version-check)
    "${pip[@]}" "torch==2.9.1" "torchvision==0.24.1"
    "${pip[@]}" "lerobot[training]==0.6.1" "torch==2.9.1" "torchvision==0.24.1"
    "${pip[@]}" -e ".[sim]" -e "$plugin" -e "$envs" "torch==2.9.1" "torchvision==0.24.1"
    "$ENV/bin/python" -c "import lerobot, torch, torchvision, crobo, lerobot_policy_crobo, lerobot_env_crobo; print('lerobot', lerobot.__version__, 'torch', torch.__version__, 'torchvision', torchvision.__version__)"
    touch "$stamp"
fi
