# CPU demo on the embedded CLEVR-style videos (crobo data clevr): a ViT-Ti/16 at 96 px with a
# small decoder, a few minutes on 2 cores. The recipe is CroBo's; only the sizes are small.
extends: crobo_vits16
# Plain-pixel loss (norm_pix_loss off) so the figure shows the decoder's own colours; with the
# paper's per-patch normalised targets a reconstruction borrows each patch's true mean and std.
model: {size: tiny, img_size: 96, decoder_dim: 192, decoder_depth: 3, decoder_heads: 6,
        norm_pix_loss: false}
data: {source: video_folder, path: runs/demo/data/videos, repeats: 4, num_workers: 1}
# lr set directly: the scaling rule gives 7.5e-6 at 8 clips, too slow for a few-minute run.
# 32 clips / 8 per step (x 4 repeats = 32 view pairs) = 4 steps a pass; 600 epochs = 150 passes
# = 600 steps (about 3.5 minutes at ~90 pairs/s on 2 idle cores).
optim: {global_batch: 8, micro_batch: 8, lr: 1.0e-3, epochs: 600, warmup_epochs: 40}
run: {out_dir: runs/demo/pretrain, log_every: 10, ckpt_every: 100, preview_every: 200}
