# ToBo: the target is a later frame (same region); the decoder sees the source [CLS] only.
# ToBo's public code adds a second, SiamMAE-style pass (cross-attention to all source tokens);
# set model.aux_patches_loss=false for the paper's "Time" ablation alone.
extends: crobo_vits16
method: tobo
model: {context: cls, mask_ratio: 0.9, aux_patches_loss: true}
views: {target: later_frame, frame_gap: [1, 96]}
run: {out_dir: runs/tobo_vits16}
