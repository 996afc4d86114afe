# CroBo, ViT-S/16 on Kinetics-400: the paper's recipe (Implementation details table), which
# follows RSP's pre-training setup.
# The batch counts clips, as RSP's and ToBo's code does: 1536 clips per optimiser step, each
# giving 2 view pairs (repeated sampling), i.e. 3,072 pairs; lr = 1.5e-4 x 1536 / 256 = 9e-4.
# 400 epochs with repeated sampling 2 = 200 passes over the videos; 40 warm-up epochs = 20 passes.
# Where the paper's text and the official code (KoreanChirs/CroBo at 0874316) differ, this follows
# the code, which made the paper's numbers: the target keeps int(N (1 - 0.9)) = 19 of 196 patches
# visible (`random_masking` in pretraining/models_crobo.py; the text's floor(0.9 N) masked would
# keep 20), and the local crop is cut from the resized 224 x 224 global view, crop then resize,
# both views mirrored together (CroBoCrop in pretraining/util/kinetics_mfmae.py).
# Point data.path at the Kinetics root (train/<label>/<id>_<start>_<end>.mp4) and
# data.annotations at its CSV, e.g.:
#   crobo pretrain --config crobo_vits16 data.path=/data/k400 data.annotations=/data/k400/train.csv
# Check the numbers first: crobo pretrain --config crobo_vits16 --plan --clips 240000
method: crobo
model:
  size: small
  img_size: 224
  patch_size: 16
  mask_ratio: 0.9
  mask_count: visible_int
  context: cls
views:
  target: crop
  global_scale: [0.5, 1.0]
  local_scale: [0.3, 0.6]
  flip_mode: shared
  local_from: global_view
  resize_mode: crop_first
  interpolation: bicubic
data:
  source: kinetics
  split: train
  repeats: 2
  num_workers: 10
optim:
  base_lr: 1.5e-4
  global_batch: 1536  # clips
  micro_batch: 96     # clips per GPU and forward = 192 view pairs
  epochs: 400
  warmup_epochs: 40
  weight_decay: 0.05
  betas: [0.9, 0.95]
run:
  out_dir: runs/crobo_vits16
  precision: auto   # bf16 on bf16 GPUs and CPUs with AMX / AVX512-BF16, fp32 on other CPUs
  ckpt_every: 500
  preview_every: 2000
