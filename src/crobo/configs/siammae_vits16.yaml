# SiamMAE: a later frame of the same video, 95% masked; cross-attention to all source tokens.
extends: crobo_vits16
method: siammae
model: {context: patches, mask_ratio: 0.95}
views: {target: later_frame, frame_gap: [4, 48]}
run: {out_dir: runs/siammae_vits16}
