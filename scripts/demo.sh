#!/usr/bin/env bash
# The embedded default, end to end on a CPU with no download:
#   1. CLEVR-style videos rendered with MuJoCo (runs/demo/data),
#   2. CroBo pre-training of a ViT-Ti/16 at 112 px on them (runs/demo/pretrain),
#   3. the encoder exported alone (runs/demo/encoder.safetensors).
# Re-running continues or reuses what is there. Extra arguments go to `crobo pretrain` as overrides.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
crobo=.venv/bin/crobo
$crobo data clevr --out runs/demo/data --videos 32 --frames 48 --size 128 --workers 2
if [ -f runs/demo/pretrain/checkpoints/last.pt ]; then
    $crobo pretrain --resume runs/demo/pretrain "$@"
else
    $crobo pretrain --config crobo_demo "$@"
fi
$crobo export runs/demo/pretrain --out runs/demo/encoder.safetensors --force
echo "reconstruction figure: runs/demo/pretrain/reconstruction.png"
