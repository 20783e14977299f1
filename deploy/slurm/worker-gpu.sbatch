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
#SBATCH --output=%x-%A_%a.out
set -euo pipefail
exec "$(dirname "${BASH_SOURCE[0]}")/worker.sh" gpu
