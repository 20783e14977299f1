#!/usr/bin/env bash
# Builds the fuzz targets with clang (libFuzzer + ASan + UBSan) in
# build-fuzz/ and runs each for SECONDS (default 60), printing exec counts.
#   tests/reliability/fuzz/run.sh [SECONDS]
# MTMARL_FUZZ_TARGETS="vault" runs only the named targets (default: all four).
# Crashes are written to build-fuzz/fuzz/crash-*; new coverage to a scratch
# corpus (the committed seed corpus is only read).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../../.." && pwd)
SECONDS_EACH=${1:-60}
BUILD=${MTMARL_FUZZ_BUILD_DIR:-$ROOT/build-fuzz}
command -v clang++ >/dev/null || { echo "run.sh: clang++ not found (apt install clang libclang-rt-14-dev)" >&2; exit 2; }
CC=clang CXX=clang++ cmake -S "$ROOT" -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DMTMARL_FUZZ=ON -DMTMARL_WITH_TORCH=OFF -DMTMARL_BUILD_TESTS=ON -DMTMARL_BUILD_BENCHMARKS=OFF >/dev/null
cmake --build "$BUILD" -j "$(nproc)" --target sweep_fuzz scenario_fuzz zarr_fuzz vault_fuzz
status=0
for t in ${MTMARL_FUZZ_TARGETS:-sweep scenario zarr vault}; do
  scratch=$(mktemp -d)
  cp "$ROOT/tests/reliability/fuzz/corpus/$t/"* "$scratch/"
  log="$BUILD/fuzz/$t.log"
  if (cd "$BUILD/fuzz" && ./${t}_fuzz -max_total_time="$SECONDS_EACH" -max_len=8192 -timeout=10 \
        -rss_limit_mb=2048 "$scratch" >"$log" 2>&1); then
    echo "fuzz $t: $(grep -Eo 'Done [0-9]+ runs in [0-9]+ second' "$log" | tail -1), no crash"
  else
    echo "fuzz $t: FAILED, see $log"; tail -n 30 "$log"; status=1
  fi
  rm -rf "$scratch"
done
exit $status
