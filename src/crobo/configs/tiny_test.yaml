# Seconds-long runs for tests and smoke checks: a tiny ViT at 32 px with a 1-block decoder.
extends: crobo_vits16
# 4 patches: the official count keeps int(4 x 0.1) = 0 of them at 90%, so the test size keeps
# masked_floor's one visible patch.
model: {size: tiny, img_size: 32, decoder_dim: 32, decoder_depth: 1, decoder_heads: 2,
        mask_count: masked_floor}
data: {source: video_folder, repeats: 2, num_workers: 0}
# 4 clips (8 view pairs) per step in 2 micro-batches of 2 clips
optim: {global_batch: 4, micro_batch: 2, lr: 1.0e-3, epochs: 8, warmup_epochs: 2}
run: {out_dir: runs/tiny_test, precision: fp32, log_every: 1, ckpt_every: 2, preview_every: 0,
      threads: 1}
