#!/usr/bin/env bash
# Wheels of what gpu_check.sh needs beyond a GPU image's torch and numpy (PyAV, simplejpeg), for
# a machine that reaches no package registry: they go to .whl/ (git-ignored), which the run
# carries, and gpu_check.sh installs them there. PYVER: that machine's Python (default 3.12).
set -euo pipefail
cd "$(dirname "$0")/.."
v=${PYVER:-3.12}
mkdir -p .whl
for spec in "av==18.1.1" "simplejpeg==1.9.0"; do
    python3 -m pip download -q --no-deps --only-binary=:all: --python-version "$v" \
        --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
        --platform manylinux2014_x86_64 -d .whl "$spec"
done
ls -la .whl
