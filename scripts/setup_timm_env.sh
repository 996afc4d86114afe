#!/usr/bin/env bash
# A second environment, .venv-timm, with real timm beside crobo, for the slow cross-check
# (tests/test_hub.py::test_timm_builds_the_exported_folder): timm.create_model('local-dir:...')
# on a `crobo export --hub` folder must give crobo's [CLS] features.
# timm imports torchvision, and PyPI's torchvision does not load beside the CPU torch 2.13.0 of
# .venv; the pair that works is torch 2.14.1 + torchvision 0.29.1 from PyPI (a CUDA build, ~5.5 GB
# of wheels; it runs on CPU). Idempotent; CROBO_TIMM_ENV picks another folder.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
ENV=${CROBO_TIMM_ENV:-.venv-timm}
if [ ! -x "$ENV/bin/python" ]; then
    "$PY" -m venv "$ENV"
fi
echo '*' > "$ENV/.gitignore"  # keep the environment out of git without editing the repo's list
stamp=$ENV/.crobo-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    "$ENV/bin/python" -m pip install --disable-pip-version-check "torch==2.14.1" "torchvision==0.29.1"
    "$ENV/bin/python" -m pip install --disable-pip-version-check "timm==1.0.31" -e ".[hub]"
    "$ENV/bin/python" -c "import timm, torch, torchvision, crobo; print('timm', timm.__version__, 'torch', torch.__version__, 'torchvision', torchvision.__version__)"
    touch "$stamp"
fi
