# CropMAE as its public Kinetics-400 script builds it (alexandre-eymael/CropMAE
# scripts/train_cropmae_k400.sh, data/util/CropMAEStrategies.py GlobalToLocal,
# models/components/DecoderBlock.py, models/SiamMAE.py):
# - views: global crop scale 0.5-1 of the frame, the local crop (scale 0.3-0.6) cut from the
#   resized global view, bilinear, each view flipped on its own;
# - 98.5% masked with int(N x 0.015) = 2 of 196 patches visible (MAE's masking code);
# - decoder 256 wide, 4 blocks, 8 heads, post-norm blocks (cross-attention, MLP 2048,
#   self-attention), dropout 0.1, no position embedding on the source tokens;
# - batch 128 x 16 GPUs = 2048 frames (no repeated sampling, so 2048 view pairs), base lr 1e-4
#   (lr 8e-4), 400 epochs, 5% (20 epochs) warm-up.
extends: crobo_vits16
method: cropmae
model: {context: patches, mask_ratio: 0.985, mask_count: visible_int, decoder_dim: 256,
        decoder_depth: 4, decoder_heads: 8, decoder_block: post_norm, decoder_hidden: 2048,
        decoder_dropout: 0.1, source_positions: false}
views: {target: crop, flip_mode: independent, local_from: global_view, interpolation: bilinear}
data: {repeats: 1}
optim: {base_lr: 1.0e-4, global_batch: 2048, micro_batch: 128, epochs: 400, warmup_epochs: 20}
run: {out_dir: runs/cropmae_vits16}
