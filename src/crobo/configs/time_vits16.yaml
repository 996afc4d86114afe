# The paper's "Time" ablation row: ToBo's target (a later frame, the same region) through the
# [CLS] bottleneck, without ToBo's second SiamMAE-style pass; CroBo's masking and the ablation
# budget (100 epochs, 20 warm-up). Frame gap 1-96 as ToBo's docs/Train.md (max_distance 96).
extends: crobo_vits16
method: time
views: {target: later_frame, local_from: frame, frame_gap: [1, 96]}
optim: {epochs: 100, warmup_epochs: 20}
run: {out_dir: runs/time_vits16}
