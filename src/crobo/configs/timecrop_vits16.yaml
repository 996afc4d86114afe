# Time + Crop ablation: a crop (inside the global crop's region) of a later frame; [CLS] bottleneck.
extends: crobo_vits16
method: timecrop
views: {target: later_crop, frame_gap: [1, 96]}
optim: {epochs: 100, warmup_epochs: 20}
run: {out_dir: runs/timecrop_vits16}
