# Masking-ratio ablation: 90% of the target patches removed; 100 epochs, 20 warm-up (paper's ablations).
extends: crobo_vits16
model: {mask_ratio: 0.90}
optim: {epochs: 100, warmup_epochs: 20}
run: {out_dir: runs/crobo_vits16_mask90}
