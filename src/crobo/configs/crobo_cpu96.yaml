# crobo_cpu at 96 px instead of 64: the same ViT-Ti/8, data, lr (5e-4) and 1,100 steps of 64 view
# pairs, so a target crop has 12 x 12 = 144 patches and int(144 x 0.1) = 14 visible at 90% masking
# (crobo_cpu has 64 and 6; the paper's 224 px / patch 16 has 196 and 19). A step is 2.35x
# crobo_cpu's FLOPs (7.52 against 3.20 GFLOP a view pair): 1,490 s of bf16 at 2 threads on a
# 2-core AMD EPYC with AVX512-BF16, against 962-987 s for crobo_cpu there (1.5x). In fp32 on 2
# cores without native bf16 it is over the 60-minute budget crobo_cpu keeps: seed 0 took about
# 13,250 s at 1 thread beside a SAC run on the other core (10-16 s a step).
# Measured before the presets followed the official code (15 visible, local crop from the frame;
# docs/LEARNING.md, seeds 0, 1 and 2, bf16): positions R2 0.459, 0.442 and 0.436 on the
# 4000-scene probe set at 96 px, mean 0.446 [0.416, 0.476] over the seeds, against a random
# ViT-Ti/8 at 96 px of 0.321 and crobo_cpu's 0.363 [0.329, 0.396] at 64 px; context gain 0.062,
# 0.061 and 0.062. Most of the rise is the input side: the random ViT's floor rises by 0.071
# from 64 to 96 px, the trained encoder by 0.083. The supervised ceiling at 96 px reads 0.846, so
# this recipe was 24% of the way from its floor to its ceiling (crobo_cpu: 19%).
# Under the official code's rules (these settings, fp32), seed 0 reads positions R2 0.407
# [0.389, 0.424], below all three old-rules seeds (16% of the way); context gain 0.065.
extends: crobo_cpu
model: {img_size: 96}
run: {out_dir: runs/crobo_cpu96}
