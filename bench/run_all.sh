#!/usr/bin/env bash
# Runs every benchmark and prints one table: measure, ours, peer, ratio,
# target, met?  Raw outputs go to $MTMARL_BENCH_OUT (default out/bench/).
#   bench/run_all.sh [BUILD_DIR] [--quick]
# --quick uses small sizes (minutes on 2 cores); the default sizes are the
# issues' (B = 480, T = 20, 320 episodes, 200 workers).
# Peers measured in the same run: the PyTorch (Python) Sable update
# (bench/peers/sable_peer.py, Debian python3-torch, same threads and batch),
# the one-episode-at-a-time evaluation loop (eval_bench "single"), and the
# raw gRPC floor (coord_bench "ping"). Growth with agents, tasks, batch, embed
# dim and workers is measured at >= 3 sizes each and fitted (summarize.py).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${1:-$ROOT/build}
QUICK=0
[ "${2:-}" = "--quick" ] || [ "${1:-}" = "--quick" ] && QUICK=1
[ "${1:-}" = "--quick" ] && BUILD=$ROOT/build
BIN=$BUILD/bin
OUT=${MTMARL_BENCH_OUT:-$ROOT/out/bench}
mkdir -p "$OUT"
PY=/usr/bin/python3
THREADS=${MTMARL_BENCH_THREADS:-1}
# Repeats of the (long) training runs, ours and the peer's; 3 for the rest.
TRAIN_REPEATS=${MTMARL_BENCH_TRAIN_REPEATS:-2}

cpu=$(awk -F': ' '/model name/{print $2; exit}' /proc/cpuinfo)
blas=$(readlink -f "$(/sbin/ldconfig -p | awk '/libblas\.so\.3 .*x86-64/{print $NF; exit}')" || echo unknown)
{
  echo "hardware: $cpu; $(nproc) cores; torch threads $THREADS; BLAS $blas"
  echo "date: $(date -u +%FT%TZ); commit: $(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo -)"
} | tee "$OUT/hardware.txt"

if [ $QUICK = 1 ]; then
  B=48; EPIS=32; ENV_S=0.2; WORKERS=50; SECS=3; RESULTS=20000; UPD=2; EMBEDS=64,128
else
  B=480; EPIS=320; ENV_S=0.3; WORKERS=200; SECS=10; RESULTS=100000; UPD=3; EMBEDS=64,128,512
fi

run() {  # name, command...
  local name=$1; shift
  echo "== $name: $*" >&2
  local start=$SECONDS
  if "$@" > "$OUT/$name.txt" 2> "$OUT/$name.err"; then
    echo "   done in $((SECONDS - start)) s" >&2
  else
    echo "   FAILED (see $OUT/$name.err)" >&2
  fi
}

"$BIN/mtenv" list --format json > "$OUT/tasks.json" 2>/dev/null || true
for n in 1 2 3; do
  run env_$n "$BIN/env_bench" --seconds "$ENV_S" --all --threads 2
done
run sampler "$BIN/sampler_bench" --family rware --rollouts 3 --episodes 16 --threads 2 --batches 20
for n in $(seq "$TRAIN_REPEATS"); do
  run train_$n "$BIN/train_bench" --embed "$EMBEDS" --algo bc --agents 4 --obs 66 --actions 5 \
    --batch "$B" --seq 20 --updates "$UPD" --device cpu
done
IFS=, read -ra EMB <<< "$EMBEDS"
for e in "${EMB[@]}"; do
  for n in $(seq "$TRAIN_REPEATS"); do
    run peer_${e}_$n env OMP_NUM_THREADS=$THREADS $PY "$ROOT/bench/peers/sable_peer.py" \
      --embed "$e" --algo bc --agents 4 --obs 66 --actions 5 --batch "$B" --seq 20 \
      --iters "$UPD" --threads "$THREADS"
  done
done
# The peer once more with the heap settings our programs apply to themselves
# (worker/runtime/allocator.h; glibc reads the same settings from these
# variables), so the table shows how much of the ratio is the allocator.
for e in "${EMB[@]}"; do
  run peerheap_${e} env OMP_NUM_THREADS=$THREADS MALLOC_MMAP_MAX_=0 MALLOC_ARENA_MAX=1 \
    MALLOC_TRIM_THRESHOLD_=1073741824 $PY "$ROOT/bench/peers/sable_peer.py" \
    --embed "$e" --algo bc --agents 4 --obs 66 --actions 5 --batch "$B" --seq 20 \
    --iters "$UPD" --threads "$THREADS"
done
# Growth at >= 3 sizes (the third size of each is the main run above/below).
for b in $((B / 4)) $((B / 2)); do
  run train_batch_$b "$BIN/train_bench" --embed 64 --algo bc --agents 4 --obs 66 --actions 5 \
    --batch "$b" --seq 20 --updates "$UPD" --device cpu
done
for k in 1 2 4 8; do
  run sampler_tasks_$k "$BIN/sampler_bench" --family rware --tasks "$k" --rollouts 2 \
    --episodes 8 --threads 2 --batches 10
done
for w in $((WORKERS / 4)) $((WORKERS / 2)); do
  run coord_w$w "$BIN/coord_bench" --workers "$w" --seconds "$SECS" --results 1000
done
run eval "$BIN/eval_bench" --tasks rware/medium-32ag,lbf/17x17-8p-10f --episodes "$EPIS" \
  --single-episodes 4 --embed 64
run coord "$BIN/coord_bench" --workers "$WORKERS" --seconds "$SECS" --results "$RESULTS"

$PY "$ROOT/bench/summarize.py" "$OUT" | tee "$OUT/summary.md"
