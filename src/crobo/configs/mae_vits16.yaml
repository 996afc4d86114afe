# MAE: one view, 75% masked, no source context (MAE's random resized crop, scale 0.2-1).
extends: crobo_vits16
method: mae
model: {context: none, mask_ratio: 0.75}
views: {target: frame, global_scale: [0.2, 1.0]}
run: {out_dir: runs/mae_vits16}
