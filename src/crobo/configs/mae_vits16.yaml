# MAE as the paper's MAE row was trained: RSP's Kinetics pipeline (huiwon-jang/RSP
# util/kinetics.py: random resized crop scale 0.5-1, aspect 3/4-4/3, bicubic, flip 0.5;
# repeated sampling 2; 1536 clips, 400 epochs, 40 warm-up) with MAE's single-view objective:
# one frame, 75% masked with int(N x 0.25) = 49 of 196 patches visible (MAE's masking code),
# no source context.
extends: crobo_vits16
method: mae
model: {context: none, mask_ratio: 0.75, mask_count: visible_int}
views: {target: frame, local_from: frame}  # no local crop
run: {out_dir: runs/mae_vits16}
