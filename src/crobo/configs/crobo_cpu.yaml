# CroBo on 2 CPU cores: ViT-Ti/8 at 64 px on CLEVR-style videos (crobo data clevr --videos 3000
# --frames 12 --size 128 --seed 0). 1,100 steps of 32 clips x 2 repeats = 64 view pairs: 23.65
# epochs, which count samples (clips x repeats), i.e. 11.8 passes over the 3,000 clips
# (`crobo pretrain --config crobo_cpu --plan --clips 3000`). The length was the 60-minute budget
# of a 2-core fp32 CPU. What it learns against a random ViT and a supervised ceiling, its wall
# time on each kind of CPU, and the runs behind every choice here: docs/LEARNING.md.
# lr 5e-4, not the 1.5e-3 used before: 1.5e-3 collapses the [CLS] (its feature rank) in the
# first 400 steps (docs/LEARNING.md, "The learning rate").
extends: crobo_vits16
method: crobo
model: {size: tiny, img_size: 64, patch_size: 8, decoder_dim: 192, decoder_depth: 4,
        decoder_heads: 6, norm_pix_loss: false}
data: {source: video_folder, path: data/clevr_pre/videos, repeats: 2, num_workers: 1}
optim: {global_batch: 32, micro_batch: 32, lr: 5.0e-4, epochs: 23.65, warmup_epochs: 2.365}
run: {out_dir: runs/crobo_cpu, log_every: 20, ckpt_every: 200, preview_every: 1000}
