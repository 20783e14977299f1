#!/usr/bin/env bash
# An array of CPU collect/eval workers.
#   sbatch --array=0-15 deploy/slurm/worker-cpu.sbatch
#SBATCH --job-name=mtworker-cpu
#SBATCH --cpus-per-task=2
#SBATCH --mem=8G
#SBATCH --time=24:00:00
#SBATCH --signal=B:TERM@90
#SBATCH --requeue
#SBATCH --output=%x-%j.out
set -euo pipefail
# slurmd runs a spooled copy of this script, so worker.sh is found through
# MTMARL_SLURM_DIR, or deploy/slurm under the directory sbatch ran in.
SLURM_DIR=${MTMARL_SLURM_DIR:-${SLURM_SUBMIT_DIR:-.}/deploy/slurm}
if [ ! -x "$SLURM_DIR/worker.sh" ]; then
  echo "worker-cpu.sbatch: $SLURM_DIR/worker.sh not found; run sbatch from the mtmarl checkout or set MTMARL_SLURM_DIR" >&2
  exit 2
fi
exec "$SLURM_DIR/worker.sh" cpu
