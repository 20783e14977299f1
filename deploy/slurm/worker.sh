#!/usr/bin/env bash
# Common body of the worker sbatch scripts: find the coordinator, run mtworker
# in the foreground (exec, so Slurm's SIGTERM reaches it).
set -euo pipefail
QUEUE=${1:?usage: worker.sh gpu|cpu}
: "${MTMARL_SHARED:?set MTMARL_SHARED to the directory holding coordinator.addr}"
MTMARL_BIN=${MTMARL_BIN:-$(dirname "$(command -v mtworker)")}
ADDR=${MTMARL_COORDINATOR:-$(cat "$MTMARL_SHARED/coordinator.addr")}
CACHE=${MTMARL_CACHE_DIR:-${TMPDIR:-/tmp}/mtmarl-cache-${SLURM_JOB_ID:-$$}}
ARGS=(--coordinator "$ADDR" --queue "$QUEUE" --cache-dir "$CACHE")
[ -n "${MTMARL_TOKEN_FILE:-}" ] && ARGS+=(--token-file "$MTMARL_TOKEN_FILE")
[ "$QUEUE" = gpu ] && ARGS+=(--device auto)
exec "$MTMARL_BIN/mtworker" "${ARGS[@]}"
