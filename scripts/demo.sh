#!/usr/bin/env bash
# The embedded default, end to end on a CPU with no download (its wall time and figures: the
# README; how the recipe got here: docs/LEARNING.md, "The demo"):
#   1. CLEVR-style videos rendered with MuJoCo (runs/demo/data) and a probe set of other scenes
#      (runs/demo/probe_data: labelled positions, colours and counts),
#   2. CroBo pre-training of a ViT-Ti/8 cut to 6 blocks, at 64 px, on the videos
#      (runs/demo/pretrain; its figure runs/demo/pretrain/reconstruction.png shows masked targets
#      rebuilt from the source [CLS]),
#   3. the encoder exported alone (runs/demo/encoder.safetensors),
#   4. what its [CLS] holds: the what-is-where probe beside a random ViT of the same architecture
#      (runs/demo/probe), and the context gain of its decoder on held-out pairs (runs/demo/recon).
# Re-running continues or reuses what is there. Extra arguments go to `crobo pretrain` as overrides.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
crobo=.venv/bin/crobo
$crobo data clevr --out runs/demo/data --videos 128 --frames 48 --size 64 --workers 2
$crobo data clevr --out runs/demo/probe_data --videos 1200 --frames 4 --size 64 --seed 11 \
    --workers 2
if [ -f runs/demo/pretrain/checkpoints/last.pt ]; then
    $crobo pretrain --resume runs/demo/pretrain "$@"
else
    $crobo pretrain --config crobo_demo "$@"
fi
$crobo export runs/demo/pretrain --out runs/demo/encoder.safetensors --force
# the floor: a random ViT of the run's architecture, initialised from the run's own seed
seed=$(.venv/bin/python -c "import yaml; print(yaml.safe_load(open('runs/demo/pretrain/config.yaml'))['run']['seed'])")
$crobo eval probe --encoder runs/demo/pretrain --encoder "random:tiny-6/8@64:$seed" \
    --data runs/demo/probe_data --out runs/demo/probe --stride 1 --gap 2 --force
mapfile -t held_out < <(.venv/bin/python -c "import json; m = json.load(open('runs/demo/probe_data/meta.json')); print('\n'.join('runs/demo/probe_data/' + v['video'] for v in m['videos'] if v['split'] == 'test'))")
$crobo eval recon --encoder runs/demo/pretrain --videos "${held_out[@]}" --out runs/demo/recon \
    --samples 8 --gain-pairs 256 --force
echo "reconstruction figures: runs/demo/pretrain/reconstruction.png, runs/demo/recon/reconstructions.png"
