#!/usr/bin/env bash
# Runs mtcoord on a (head or service) node for the duration of a sweep.
#   sbatch deploy/slurm/coordinator.sbatch
# Workers find it through $MTMARL_SHARED/coordinator.addr (a shared filesystem).
#SBATCH --job-name=mtcoord
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=7-00:00:00
#SBATCH --signal=B:TERM@60
#SBATCH --output=%x-%j.out
set -euo pipefail
: "${MTMARL_SHARED:?set MTMARL_SHARED to a directory on the shared filesystem}"
MTMARL_BIN=${MTMARL_BIN:-$(dirname "$(command -v mtcoord)")}
PORT=${MTCOORD_PORT:-7070}
DATA=${MTCOORD_DATA_DIR:-$MTMARL_SHARED/coordinator}
mkdir -p "$DATA"
# Binding beyond loopback requires a token (no default password) and TLS, or
# --allow-plaintext on a trusted cluster network (set MTCOORD_TLS_ARGS to use
# "--tls-cert C --tls-key K" instead).
: "${MTMARL_TOKEN_FILE:?set MTMARL_TOKEN_FILE (a chmod-600 file with >= 16 random characters)}"
TOKEN_ARGS=(--token-file "$MTMARL_TOKEN_FILE" ${MTCOORD_TLS_ARGS:---allow-plaintext})
echo "$(hostname):$PORT" > "$MTMARL_SHARED/coordinator.addr.tmp"
mv "$MTMARL_SHARED/coordinator.addr.tmp" "$MTMARL_SHARED/coordinator.addr"
# exec so SIGTERM from Slurm reaches mtcoord, which drains and closes SQLite.
exec "$MTMARL_BIN/mtcoord" --data-dir "$DATA" --listen "0.0.0.0:$PORT" "${TOKEN_ARGS[@]}"
