# CroBo, ViT-S/16 on Kinetics-400: the paper's recipe (Implementation details table).
# 400 epochs with repeated sampling 2 = 200 passes over the videos; 40 warm-up epochs = 20 passes.
# Point data.path at the Kinetics root (train/<label>/<id>_<start>_<end>.mp4) and data.annotations
# at its CSV, e.g.:  crobo pretrain --config crobo_vits16 data.path=/data/k400 data.annotations=/data/k400/train.csv
method: crobo
model:
  size: small
  img_size: 224
  patch_size: 16
  mask_ratio: 0.9
  context: cls
views:
  target: crop
  global_scale: [0.5, 1.0]
  local_scale: [0.3, 0.6]
  flip_mode: shared
data:
  source: kinetics
  split: train
  repeats: 2
  num_workers: 10
optim:
  base_lr: 1.5e-4
  global_batch: 1536
  micro_batch: 192
  epochs: 400
  warmup_epochs: 40
  weight_decay: 0.05
  betas: [0.9, 0.95]
run:
  out_dir: runs/crobo_vits16
  precision: bf16
  ckpt_every: 500
  preview_every: 2000
