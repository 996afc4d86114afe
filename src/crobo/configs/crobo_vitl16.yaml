# CroBo, ViT-L/16 (ablation scale: 100 epochs, 20 warm-up).
extends: crobo_vits16
model: {size: large}
optim: {epochs: 100, warmup_epochs: 20, micro_batch: 32}  # 32 clips = 64 view pairs per forward
run: {out_dir: runs/crobo_vitl16}
