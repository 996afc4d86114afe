# Masking-ratio ablation: 90% of the target patches removed (the official code's count, int(0.1 N) = 19 of 196 visible); the
# paper's ablation budget: 100 epochs, 20 warm-up.
extends: crobo_vits16
model: {mask_ratio: 0.90}
optim: {epochs: 100, warmup_epochs: 20}
run: {out_dir: runs/crobo_vits16_mask90}
