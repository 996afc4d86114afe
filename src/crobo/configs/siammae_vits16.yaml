# SiamMAE: a later frame of the same video (same region, gap 4-48), 95% masked with
# int(N x 0.05) = 9 of 196 patches visible (MAE's masking code); the decoder's target tokens
# cross-attend to all source tokens through RSP's / ToBo's cross_self block (RSP models_rsp.py
# CSABlock). Data pipeline and schedule as RSP's (1536 clips, repeated sampling 2).
extends: crobo_vits16
method: siammae
model: {context: patches, mask_ratio: 0.95, mask_count: visible_int, decoder_block: cross_self}
views: {target: later_frame, local_from: frame, frame_gap: [4, 48]}
run: {out_dir: runs/siammae_vits16}
