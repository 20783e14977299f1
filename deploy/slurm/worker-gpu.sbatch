#!/usr/bin/env bash
# An array of GPU train workers, one GPU each.
#   sbatch --array=0-7 deploy/slurm/worker-gpu.sbatch
# Preemption / time limit: Slurm signals SIGTERM 90 s early (--signal); the
# worker checkpoints, reports PREEMPTED and the job resumes on another worker.
#SBATCH --job-name=mtworker-gpu
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=8
#SBATCH --mem=32G
#SBATCH --time=24:00:00
#SBATCH --signal=B:TERM@90
#SBATCH --requeue
#SBATCH --output=%x-%j.out
set -euo pipefail
# slurmd runs a spooled copy of this script, so worker.sh is found through
# MTMARL_SLURM_DIR, or deploy/slurm under the directory sbatch ran in.
SLURM_DIR=${MTMARL_SLURM_DIR:-${SLURM_SUBMIT_DIR:-.}/deploy/slurm}
if [ ! -x "$SLURM_DIR/worker.sh" ]; then
  echo "worker-gpu.sbatch: $SLURM_DIR/worker.sh not found; run sbatch from the mtmarl checkout or set MTMARL_SLURM_DIR" >&2
  exit 2
fi
exec "$SLURM_DIR/worker.sh" gpu
