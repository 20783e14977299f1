#!/usr/bin/env bash
# An array of CPU collect/eval workers.
#   sbatch --array=0-15 deploy/slurm/worker-cpu.sbatch
#SBATCH --job-name=mtworker-cpu
#SBATCH --cpus-per-task=2
#SBATCH --mem=8G
#SBATCH --time=24:00:00
#SBATCH --signal=B:TERM@90
#SBATCH --requeue
#SBATCH --output=%x-%A_%a.out
set -euo pipefail
exec "$(dirname "${BASH_SOURCE[0]}")/worker.sh" cpu
