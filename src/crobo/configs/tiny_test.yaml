# Seconds-long runs for tests and smoke checks: a tiny ViT at 32 px with a 1-block decoder.
extends: crobo_vits16
model: {size: tiny, img_size: 32, decoder_dim: 32, decoder_depth: 1, decoder_heads: 2}
data: {source: video_folder, repeats: 2, num_workers: 0}
# 4 clips (8 view pairs) per step in 2 micro-batches of 2 clips
optim: {global_batch: 4, micro_batch: 2, lr: 1.0e-3, epochs: 8, warmup_epochs: 2}
run: {out_dir: runs/tiny_test, precision: fp32, log_every: 1, ckpt_every: 2, preview_every: 0,
      threads: 1}
