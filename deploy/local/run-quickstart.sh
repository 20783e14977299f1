#!/usr/bin/env bash
# The main job on the embedded local cluster, after the build. Until the
# service (coordinator, workers, mtctl) exists, it runs the most complete
# pipeline that does: it lists the tasks and the components present.
set -euo pipefail
BUILD=${1:?usage: run-quickstart.sh BUILD_DIR}
BIN=$BUILD/bin
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)

if [ -x "$BIN/mtctl" ] && [ -x "$BIN/mtcoord" ] && [ -x "$BIN/mtworker" ]; then
  DATA=${MTMARL_DATA_DIR:-$ROOT/out/quickstart}
  "$BIN/mtctl" up --data-dir "$DATA" --cpu-workers 2 --gpu-workers 1
  trap '"$BIN/mtctl" down --data-dir "$DATA" || true' EXIT
  "$BIN/mtctl" submit "$ROOT/examples/quickstart.yaml" --wait
  "$BIN/mtctl" results --env lbf
elif [ -x "$BIN/mtenv" ]; then
  echo "The service is not built yet; running the environment pipeline instead."
  "$BIN/mtenv" list
  "$BIN/mtenv" rollout lbf/8x8-2p-2f --policy expert --episodes 320 --seed 0
else
  echo "Foundation only: built $(ls "$BIN" 2>/dev/null | wc -l) program(s); see README.md." >&2
fi
