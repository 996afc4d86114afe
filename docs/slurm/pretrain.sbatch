#!/bin/bash
# CroBo ViT-S/16 on Kinetics-400 across 2 nodes x 8 GPUs with torchrun (one task per node).
# The global batch (1536 clips = 3072 view pairs with repeated sampling 2) and the lr schedule do
# not depend on the number of GPUs: crobo derives gradient accumulation from
# optim.global_batch / (optim.micro_batch x world size), both in clips: 1536 / (96 x 16) = 1 here.
#SBATCH --job-name=crobo-vits16
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=8
#SBATCH --cpus-per-task=96
#SBATCH --time=48:00:00
#SBATCH --output=%x-%j.out
# 3 min before the time limit: SIGTERM to torchrun, which passes it to every rank; each finishes
# its step, rank 0 writes it to last.pt, and the job exits 143. Submit again to continue exactly.
#SBATCH --signal=TERM@180
set -euo pipefail
head_node=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
export OMP_NUM_THREADS=4
# torchrun's grace between passing SIGTERM on and SIGKILL: a step plus last.pt's write (read by
# torch releases that have torchrun --shutdown-timeout; older ones wait 30 s)
export TORCH_ELASTIC_SHUTDOWN_TIMEOUT=120
RUN=${RUN:-runs/crobo_vits16}
if [ -f "$RUN/checkpoints/last.pt" ]; then
    ARGS=(--resume "$RUN")                 # requeued jobs continue exactly
else
    ARGS=(--config crobo_vits16 data.path=/datasets/kinetics400 \
          data.annotations=/datasets/kinetics400/annotations/train.csv \
          data.manifest="$RUN/manifest.json" run.out_dir="$RUN" optim.micro_batch=96)
fi
srun torchrun \
    --nnodes="$SLURM_NNODES" --nproc_per_node=8 \
    --rdzv_backend=c10d --rdzv_endpoint="$head_node:29500" --rdzv_id="$SLURM_JOB_ID" \
    -m crobo pretrain "${ARGS[@]}"
