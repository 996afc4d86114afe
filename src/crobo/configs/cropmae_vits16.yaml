# CropMAE: a crop of the same frame, 98.5% masked; the decoder cross-attends to all source tokens.
# Settings of CropMAE's public Kinetics-400 script: decoder 256 wide, 4 blocks, 8 heads; base lr
# 1e-4; no repeated sampling; 5% warm-up; batch 128 x 16 GPUs. Its code flips each view on its own.
extends: crobo_vits16
method: cropmae
model: {context: patches, mask_ratio: 0.985, decoder_dim: 256, decoder_depth: 4, decoder_heads: 8}
views: {target: crop, flip_mode: independent}
data: {repeats: 1}
optim: {base_lr: 1.0e-4, global_batch: 2048, micro_batch: 128, epochs: 400, warmup_epochs: 20}
run: {out_dir: runs/cropmae_vits16}
