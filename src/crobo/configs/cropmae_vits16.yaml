# CropMAE: a crop of the same frame; the decoder cross-attends to all source tokens.
# CropMAE's code flips each view independently.
extends: crobo_vits16
method: cropmae
model: {context: patches, mask_ratio: 0.985}
views: {target: crop, flip_mode: independent}
run: {out_dir: runs/cropmae_vits16}
