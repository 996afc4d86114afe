# CroBo on 2 CPU cores: ViT-Ti/8 at 64 px on CLEVR-style videos (crobo data clevr --videos 3000
# --frames 12 --size 128 --seed 0). 1,860 steps of 64 view pairs, about 35 minutes on 2 idle cores
# with AMX bf16; about 100 minutes in fp32 on a 2-core CPU without it (19.5 pairs/s, docs/SPEED.md).
# Measured (seed 0, docs/LEARNING.md): positions R2 0.346 [0.328, 0.364] on the 4000-scene probe
# set against a random ViT's 0.250 and the supervised ceiling's 0.840; context gain 0.095. It
# learns what-is-where, but only 16% of the way from the floor to the ceiling.
# The lr is the lead: at 400 steps 1.5e-3 collapses the [CLS] (feature rank 19-28, random 70)
# where 5e-4 keeps 45-51 and reads 0.307 / 0.238 on two seeds against 0.190 / 0.219; no full
# schedule has run at 5e-4 yet, so the preset keeps the lr its figure was measured with.
extends: crobo_vits16
method: crobo
model: {size: tiny, img_size: 64, patch_size: 8, decoder_dim: 192, decoder_depth: 4,
        decoder_heads: 6, norm_pix_loss: false}
data: {source: video_folder, path: data/clevr_pre/videos, repeats: 2, num_workers: 1}
optim: {global_batch: 32, micro_batch: 32, lr: 1.5e-3, epochs: 40, warmup_epochs: 4}
run: {out_dir: runs/crobo_cpu, log_every: 20, ckpt_every: 200, preview_every: 1000}
