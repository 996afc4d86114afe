# CPU demo on the embedded CLEVR-style videos (crobo data clevr): a ViT-Ti/16 at 112 px with a
# small decoder, a few minutes on 2 cores. The recipe is CroBo's; only the sizes are small.
extends: crobo_vits16
model: {size: tiny, img_size: 112, decoder_dim: 256, decoder_depth: 4, decoder_heads: 8}
data: {source: video_folder, path: runs/demo/data/videos, repeats: 4, num_workers: 1}
# lr set directly: the scaling rule gives 3.75e-5 at batch 64, too slow for a few-minute run.
optim: {global_batch: 64, micro_batch: 64, lr: 5.0e-4, epochs: 600, warmup_epochs: 40}
run: {out_dir: runs/demo/pretrain, log_every: 10, ckpt_every: 50, preview_every: 100, threads: 0}
