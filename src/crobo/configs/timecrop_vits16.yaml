# The paper's "Time + Crop" ablation row: a crop (inside the global crop's region) of a later
# frame through the [CLS] bottleneck; the ablation budget (100 epochs, 20 warm-up).
extends: crobo_vits16
method: timecrop
views: {target: later_crop, frame_gap: [1, 96]}
optim: {epochs: 100, warmup_epochs: 20}
run: {out_dir: runs/timecrop_vits16}
