# The paper's "Crop" ablation row (= CroBo) at the ablation budget: 100 epochs, 20 warm-up.
extends: crobo_vits16
method: crop
optim: {epochs: 100, warmup_epochs: 20}
run: {out_dir: runs/crop_vits16}
