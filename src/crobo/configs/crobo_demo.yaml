# CPU demo on the embedded CLEVR-style videos (crobo data clevr): a ViT-Ti/8 cut to 6 blocks at
# 64 px with a small decoder, trained on 2 cores (run by scripts/demo.sh). Its figures and wall
# time: the README; how the recipe got here: docs/LEARNING.md, "The demo".
# The recipe is CroBo's and the crobo_cpu preset's (lr 5e-4, the paper's per-patch normalised
# targets); only the sizes are small.
# Patch 8 at 64 px gives an 8 x 8 grid, so a 90%-masked target keeps int(64 x 0.1) = 6 visible
# patches (the official code's count; the paper's 14 x 14 keeps 19; a 96 px / patch 16 grid would
# keep 3, too few to place the crop).
extends: crobo_vits16
# 6 of ViT-Ti's 12 blocks and a 2-block, 128-wide decoder: the step of the demo before
# 2026-12-22 (12 blocks, 3 x 192) / 2.4, at the same figures (docs/LEARNING.md, "The demo").
# norm_pix_loss on, the paper's default: 480 normalised steps read positions as 640
# plain-pixel ones did, over seeds 0-4 (docs/LEARNING.md); the reconstruction figures then show
# each patch with its true mean and std, and say so.
model: {size: tiny, depth: 6, img_size: 64, patch_size: 8, decoder_dim: 128, decoder_depth: 2,
        decoder_heads: 4, norm_pix_loss: true}
data: {source: video_folder, path: runs/demo/data/videos, repeats: 4, num_workers: 1}
# lr set directly: the scaling rule gives 9.4e-6 at 16 clips, too slow for a few-minute run;
# 5e-4 as crobo_cpu (1e-3, the demo's lr until 2026-12-18, collapses the [CLS]: feature rank 30
# against 44 at 5e-4 after 320 steps, docs/LEARNING.md).
# 128 clips / 16 per step (x 4 repeats = 64 view pairs) = 8 steps a pass; epochs count samples
# (clips x repeats), so 240 epochs = 60 passes = 480 steps.
optim: {global_batch: 16, micro_batch: 16, lr: 5.0e-4, epochs: 240, warmup_epochs: 30}
# torch's threads (2 on 2 cores) beside the loader's worker: faster than 1 thread on idle cores
# (docs/LEARNING.md); on a loaded machine run.threads=1 is faster.
# seed 1: the first of seeds 0-4 whose [CLS] reads positions clear of its random ViT's
# (random:tiny-6/8@64:1) on the demo's 1,200-scene probe set; which seeds do: docs/LEARNING.md.
run: {out_dir: runs/demo/pretrain, seed: 1, log_every: 10, ckpt_every: 100, preview_every: 100}
