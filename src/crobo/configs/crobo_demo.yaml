# CPU demo on the embedded CLEVR-style videos (crobo data clevr): a ViT-Ti/8 at 64 px with a
# small decoder, about 6 minutes of training on 2 cores with AMX bf16 (~5x more on a CPU
# without native bf16, which trains in fp32: docs/SPEED.md). The recipe is CroBo's; only the
# sizes are small.
# Patch 8 at 64 px gives an 8 x 8 grid, so a 90%-masked target keeps 7 visible patches (the
# paper's 14 x 14 keeps 20; a 96 px / patch 16 grid would keep 3, too few to place the crop).
extends: crobo_vits16
# Plain-pixel loss (norm_pix_loss off) so the figure shows the decoder's own colours; with the
# paper's per-patch normalised targets a reconstruction borrows each patch's true mean and std.
model: {size: tiny, img_size: 64, patch_size: 8, decoder_dim: 192, decoder_depth: 3,
        decoder_heads: 6, norm_pix_loss: false}
data: {source: video_folder, path: runs/demo/data/videos, repeats: 4, num_workers: 1}
# lr set directly: the scaling rule gives 9.4e-6 at 16 clips, too slow for a few-minute run.
# 128 clips / 16 per step (x 4 repeats = 64 view pairs) = 8 steps a pass; epochs count samples
# (clips x repeats), so 160 epochs = 40 passes = 320 steps.
optim: {global_batch: 16, micro_batch: 16, lr: 1.0e-3, epochs: 160, warmup_epochs: 20}
# One training thread beside the loader's worker: two threads fight the worker for the 2 cores
# (measured 12 view pairs/s with 2 threads against ~55 with one, on a loaded machine).
run: {out_dir: runs/demo/pretrain, threads: 1, log_every: 10, ckpt_every: 100, preview_every: 100}
