# ToBo as its public code builds it (naver-ai/tobo docs/Train.md, models_tobo.py,
# main_pretrain_tobo.py): the target is a later frame (same region, gap up to 96 frames), 90%
# masked with int(N x 0.1) = 19 of 196 patches visible (MAE's masking code); two decoder passes
# through the same blocks, summed with weight 1 each: the bottleneck pass (source [CLS] only,
# path "sm": self-attention + MLP) and a SiamMAE-style pass (target [CLS] + cross-attention to
# all source tokens, path "csm": the cross_self block). Batch 24 x 8 accum x 8 GPUs = 1536 clips.
# For the paper's "Time" ablation alone see time_vits16.
extends: crobo_vits16
method: tobo
model: {context: cls, mask_ratio: 0.9, mask_count: visible_int, aux_patches_loss: true,
        decoder_block: cross_self}
views: {target: later_frame, local_from: frame, frame_gap: [1, 96]}
run: {out_dir: runs/tobo_vits16}
