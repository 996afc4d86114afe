# CroBo, ViT-B/16 (ablation scale: 100 epochs, 20 warm-up).
extends: crobo_vits16
model: {size: base}
optim: {epochs: 100, warmup_epochs: 20, micro_batch: 64}  # 64 clips = 128 view pairs per forward
run: {out_dir: runs/crobo_vitb16}
