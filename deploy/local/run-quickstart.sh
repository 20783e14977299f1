#!/usr/bin/env bash
# The main job on the embedded local cluster, after the build
# (deploy/quickstart.sh calls it with the build dir):
#   mtctl up → mtctl submit examples/quickstart.yaml --wait → mtctl results → mtctl down
# It runs the most complete pipeline the build contains and never fails just
# because a program is missing (each tier says what it skipped):
#   1. mtctl + mtcoord + mtworker: the full sweep, then the results table;
#   2. mtctl + mtcoord only: the sweep's expansion (--dry-run) on a local coordinator;
#   3. mtenv only: the task list and a 320-episode expert rollout.
# Environment: MTMARL_DATA_DIR (default out/quickstart; kept between runs, so a
# re-run re-submits idempotently and prints the stored results at once; set
# MTMARL_FRESH=1 to start from an empty directory), MTMARL_CPU_WORKERS (2),
# MTMARL_GPU_WORKERS (1), MTMARL_SWEEP (examples/quickstart.yaml).
set -euo pipefail
BUILD=${1:?usage: run-quickstart.sh BUILD_DIR}
BIN=$BUILD/bin
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
DATA=${MTMARL_DATA_DIR:-$ROOT/out/quickstart}
SWEEP=${MTMARL_SWEEP:-$ROOT/examples/quickstart.yaml}
CPU_WORKERS=${MTMARL_CPU_WORKERS:-2}
GPU_WORKERS=${MTMARL_GPU_WORKERS:-1}
export MTCTL_DATA_DIR=$DATA

have() { [ -x "$BIN/$1" ]; }
step() { printf '\n==> %s\n' "$*"; }

if have mtctl && have mtcoord; then
  if [ "${MTMARL_FRESH:-0}" = 1 ]; then
    "$BIN/mtctl" down >/dev/null 2>&1 || true
    rm -rf "$DATA"
  fi
  workers=(--cpu-workers "$CPU_WORKERS" --gpu-workers "$GPU_WORKERS")
  have mtworker || workers=(--cpu-workers 0 --gpu-workers 0)
  step "Starting the local cluster in $DATA"
  "$BIN/mtctl" up "${workers[@]}"
  trap '"$BIN/mtctl" down || true' EXIT
  if ! have mtworker; then
    echo "mtworker is not built: showing the sweep's expansion only."
    "$BIN/mtctl" submit "$SWEEP" --dry-run
    exit 0
  fi
  step "Running $(basename "$SWEEP") (live progress below)"
  start=$SECONDS
  rc=0
  "$BIN/mtctl" submit "$SWEEP" --wait || rc=$?
  echo "sweep: $((SECONDS - start)) s"
  step "Results: normalised return on the held-out LBF test tasks (mean over seeds)"
  "$BIN/mtctl" results --env lbf --pivot rows=train_tasks,cols=algorithm || rc=$?
  step "Per group (n, mean, std, stderr, 95% CI)"
  "$BIN/mtctl" results --env lbf || rc=$?
  # The report's one-line reading: MT / ST at the largest k with its CI.
  step "What it measured (figures and tables: $DATA/report/index.html)"
  sweep_name=$(sed -n 's/^name: *//p' "$SWEEP" | head -1)
  "$BIN/mtctl" report "$sweep_name" --out "$DATA/report" 2>&1 >/dev/null |
    sed -n 's/^report: \([a-z]*: multi-task\)/\1/p' || true
  if [ "$rc" -ne 0 ]; then
    echo "Some jobs failed: mtctl jobs --state failed,upstream_failed; mtctl logs JOB" >&2
    echo "Logs of every process: $DATA/logs/" >&2
  fi
  exit "$rc"
elif have mtenv; then
  echo "The service (mtctl, mtcoord) is not built; running the environment pipeline instead."
  "$BIN/mtenv" list
  "$BIN/mtenv" rollout lbf/8x8-2p-2f --policy expert --episodes 320 --seed 0
else
  echo "Foundation only: built $(ls "$BIN" 2>/dev/null | wc -l) program(s); see README.md." >&2
fi
