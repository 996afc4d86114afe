# CroBo on 2 CPU cores: ViT-Ti/8 at 64 px on CLEVR-style videos (crobo data clevr --videos 3000
# --frames 12 --size 128 --seed 0). 1,100 steps of 64 view pairs (23.65 passes over the 3,000
# clips), about 60 minutes in fp32 on 2 idle cores without AMX (19.5 pairs/s, docs/SPEED.md).
# Measured (docs/LEARNING.md) before the presets followed the official code (7 of 64 visible, the
# local crop cut from the frame; now 6, cut from the resized global view): positions R2 0.372, 0.349 and 0.363 on seeds 0, 1 (fp32) and 2
# (bf16), mean 0.361 [0.333, 0.390] over the seeds, on the 4000-scene probe set, against a random
# ViT's 0.250 and the supervised ceiling's 0.840; context gain 0.095 / 0.093 / 0.102. It learns
# what-is-where, but only ~20% of the way from the floor to the ceiling; 5x the steps
# (optim.epochs=118.25, bf16) reads 0.412, gain 0.200; a 2- or 8-block decoder reads the same.
# On a CPU with AMX, run.precision: auto trains in bf16 (same figures: 0.376): ~14 min at 2 threads.
# lr 5e-4, not the 1.5e-3 used before: 1.5e-3 collapses the [CLS] in the first 400 steps (feature
# rank 19-28 against a random ViT's 70) and reached 0.346 only after 1,860 steps; at 5e-4 the rank
# stays at 45-58 and these 1,100 steps read 0.372.
extends: crobo_vits16
method: crobo
model: {size: tiny, img_size: 64, patch_size: 8, decoder_dim: 192, decoder_depth: 4,
        decoder_heads: 6, norm_pix_loss: false}
data: {source: video_folder, path: data/clevr_pre/videos, repeats: 2, num_workers: 1}
optim: {global_batch: 32, micro_batch: 32, lr: 5.0e-4, epochs: 23.65, warmup_epochs: 2.365}
run: {out_dir: runs/crobo_cpu, log_every: 20, ckpt_every: 200, preview_every: 1000}
