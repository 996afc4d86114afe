# Masking-ratio ablation: 97.5% of the target patches removed, int(196 x 0.025) = 4 visible (the
# official code's count). The authors' mask-ratio table (SeokminLee-Chris/CroBo misc/README.md)
# has this row beside 75 / 90 / 95%; the paper's ablation budget: 100 epochs, 20 warm-up.
extends: crobo_vits16
model: {mask_ratio: 0.975}
optim: {epochs: 100, warmup_epochs: 20}
run: {out_dir: runs/crobo_vits16_mask975}
