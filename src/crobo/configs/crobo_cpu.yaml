# CroBo on 2 CPU cores (PROVISIONAL: being measured): ViT-Ti/8 at 64 px on CLEVR-style videos.
extends: crobo_vits16
method: crobo
model: {size: tiny, img_size: 64, patch_size: 8, decoder_dim: 192, decoder_depth: 4,
        decoder_heads: 6, norm_pix_loss: false}
data: {source: video_folder, path: data/clevr_pre/videos, repeats: 2, num_workers: 1}
optim: {global_batch: 32, micro_batch: 32, lr: 1.5e-3, epochs: 40, warmup_epochs: 4}
run: {out_dir: runs/crobo_cpu, log_every: 20, ckpt_every: 200, preview_every: 1000}
