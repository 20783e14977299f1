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
# Training (docs/performance.md, 'Training'): ours and the peer do equal work
# (the peer's --work equal), with the same torch threads, the same allocator
# settings (the verdict pair: our heap settings on both sides; a second pair:
# plain glibc on both) and the same number of repeats; packed vs padded on the
# training mixes of the task registry (bench/mixes.py) and packed time vs
# N_max. MTMARL_BENCH_ONLY=train (or other) runs the training rows only (or the rest).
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
ONLY=${MTMARL_BENCH_ONLY:-}  # empty: everything; "train" or "other": one part
want() { [ -z "$ONLY" ] || [ "$ONLY" = "$1" ]; }
# Our programs' heap settings (worker/runtime/allocator.h) as glibc's
# variables, for the peer; train_bench applies them itself (and the variables
# say the same). MTMARL_MALLOC_DEFAULTS=1 makes train_bench keep glibc's.
HEAP=(MALLOC_MMAP_MAX_=0 MALLOC_ARENA_MAX=1 MALLOC_TRIM_THRESHOLD_=1073741824)

cpu=$(awk -F': ' '/model name/{print $2; exit}' /proc/cpuinfo)
blas=$(readlink -f "$(/sbin/ldconfig -p | awk '/libblas\.so\.3 .*x86-64/{print $NF; exit}')" || echo unknown)
{
  echo "hardware: $cpu; $(nproc) cores; torch threads $THREADS; BLAS $blas"
  echo "date: $(date -u +%FT%TZ); commit: $(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo -)"
} | tee "$OUT/hardware.txt"

# B_MIX: the batch of the training-mix rows (packed vs padded, N_max growth).
if [ $QUICK = 1 ]; then
  B=48; B_MIX=24; EPIS=32; ENV_S=0.2; WORKERS=50; SECS=3; RESULTS=20000; UPD=2
else
  B=480; B_MIX=480; EPIS=320; ENV_S=0.3; WORKERS=200; SECS=10; RESULTS=100000; UPD=3
fi
EMBEDS=64,128,512
MIX_EMBEDS=64,512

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
if want other; then
  for n in 1 2 3; do
    run env_$n "$BIN/env_bench" --seconds "$ENV_S" --all --threads 2
  done
  run sampler "$BIN/sampler_bench" --family rware --rollouts 3 --episodes 16 --threads 2 --batches 20
fi
IFS=, read -ra EMB <<< "$EMBEDS"
if want train; then
  # Ours vs the peer, equal work. train_N / peerheap_E_N: our heap settings
  # on both sides (the verdict); trainglibc_N / peer_E_N: plain glibc on both.
  TB=(--algo bc --agents 4 --obs 66 --actions 5 --batch "$B" --seq 20 --updates "$UPD"
      --device cpu --threads "$THREADS")
  PEER=("$ROOT/bench/peers/sable_peer.py" --work equal --algo bc --agents 4 --obs 66
        --actions 5 --batch "$B" --seq 20 --iters "$UPD" --threads "$THREADS")
  for n in $(seq "$TRAIN_REPEATS"); do
    run train_$n env OMP_NUM_THREADS=$THREADS "${HEAP[@]}" "$BIN/train_bench" --embed "$EMBEDS" "${TB[@]}"
    run trainglibc_$n env OMP_NUM_THREADS=$THREADS MTMARL_MALLOC_DEFAULTS=1 "$BIN/train_bench" \
      --embed "$EMBEDS" "${TB[@]}"
    for e in "${EMB[@]}"; do
      run peerheap_${e}_$n env OMP_NUM_THREADS=$THREADS "${HEAP[@]}" $PY "${PEER[@]}" --embed "$e"
      run peer_${e}_$n env OMP_NUM_THREADS=$THREADS $PY "${PEER[@]}" --embed "$e"
    done
  done
  # The paper's training mixes, packed vs padded (B_MIX sequences split evenly
  # over the family's train tasks, each at its real agent count, padded to
  # the family's N_max).
  for fam in rware connector lbf smax; do
    mix=$($PY "$ROOT/bench/mixes.py" "$OUT/tasks.json" "$fam") || continue
    for n in $(seq "$TRAIN_REPEATS"); do
      # shellcheck disable=SC2086  # $mix is a list of flags
      run mix_${fam}_$n "$BIN/train_bench" --embed "$MIX_EMBEDS" --algo bc $mix --batch "$B_MIX" \
        --seq 20 --updates "$UPD" --device cpu --threads "$THREADS" --execution packed,padded
    done
  done
  # The user-facing figure: the peer (which has no packing) on the RWARE mix's
  # padded batch, to compare with ours packed on the same mix (embed 64).
  for n in $(seq "$TRAIN_REPEATS"); do
    run peermix_rware_64_$n env OMP_NUM_THREADS=$THREADS "${HEAP[@]}" $PY \
      "$ROOT/bench/peers/sable_peer.py" --work equal --algo bc --agents 32 --obs 66 --actions 5 \
      --batch "$B_MIX" --seq 20 --iters "$UPD" --threads "$THREADS" --embed 64
  done
  # Update time vs N_max: the RWARE mix padded to 8, 16 and 32 slots.
  for nmax in 8 16 32; do
    mix=$($PY "$ROOT/bench/mixes.py" "$OUT/tasks.json" rware --nmax "$nmax") || continue
    for n in $(seq "$TRAIN_REPEATS"); do
      # shellcheck disable=SC2086
      run nmax_${nmax}_$n "$BIN/train_bench" --embed 64 --algo bc $mix --batch "$B_MIX" \
        --seq 20 --updates "$UPD" --device cpu --threads "$THREADS" --execution packed,padded
    done
  done
fi
# Growth at >= 3 sizes (the third size of each is the main run above/below).
if want train; then
  for b in $((B / 4)) $((B / 2)); do
    run train_batch_$b env "${HEAP[@]}" "$BIN/train_bench" --embed 64 --algo bc --agents 4 \
      --obs 66 --actions 5 --batch "$b" --seq 20 --updates "$UPD" --device cpu --threads "$THREADS"
  done
fi
if want other; then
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
fi

$PY "$ROOT/bench/summarize.py" "$OUT" | tee "$OUT/summary.md"
