#!/usr/bin/env bash
# Every GPU question in one call (benchmarks/gpu_check.py says what it measures):
#   bash benchmarks/gpu_check.sh            # on a GPU, <= 6 minutes; writes gpu_check.{json,md}
#   bash benchmarks/gpu_check.sh --smoke    # on a CPU, seconds: every code path at tiny sizes
# Python: $PYTHON, else the repo's .venv, else python3 (a GPU machine's own torch). crobo is
# imported from src/, so no install is needed. A machine without a package registry gets PyAV
# and simplejpeg from wheels in .whl/ (made beforehand by benchmarks/gpu_wheels.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-}
if [ -z "$PY" ]; then
    if [ -x .venv/bin/python ]; then PY=.venv/bin/python; else PY=python3; fi
fi
if ! "$PY" -c "import av, simplejpeg" 2>/dev/null; then
    if compgen -G ".whl/*.whl" >/dev/null; then
        "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
            --target /tmp/crobo-gpu-site .whl/*.whl
        export PYTHONPATH=/tmp/crobo-gpu-site${PYTHONPATH:+:$PYTHONPATH}
    else
        echo "gpu_check: PyAV and simplejpeg are missing for $PY: pip install 'crobo[video,shards]'," \
            "or on a machine without a registry bring wheels (bash benchmarks/gpu_wheels.sh)" >&2
        exit 2
    fi
fi
export PYTHONPATH=src:benchmarks${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
exec "$PY" benchmarks/gpu_check.py "$@"
