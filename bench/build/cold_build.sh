#!/usr/bin/env bash
# The cold build, two commits side by side on this machine: a fresh clone of
# each, ccache off, the README's configure and `cmake --build -j JOBS`, one
# after the other (BASE first unless ORDER=new-first). Prints each wall time
# and the ratio NEW/BASE with its verdict (met when NEW <= BASE).
#
#   bench/build/cold_build.sh BASE_COMMIT [NEW_COMMIT (default HEAD)]
#
# Environment: JOBS (default nproc), NICE (default 0; e.g. -5 to keep other
# users' work from skewing the pair), OUT (default /tmp/mtmarl-cold-build).
# Cost: two full builds (about 2 x 11 min on 2 cores).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
BASE=$(git -C "$ROOT" rev-parse --short "${1:?usage: cold_build.sh BASE_COMMIT [NEW_COMMIT]}")
NEW=$(git -C "$ROOT" rev-parse --short "${2:-HEAD}")
JOBS=${JOBS:-$(nproc)}
NICE=${NICE:-0}
OUT=${OUT:-/tmp/mtmarl-cold-build}
mkdir -p "$OUT"
order=("$BASE" "$NEW")
[ "${ORDER:-}" = new-first ] && order=("$NEW" "$BASE")

declare -A secs
for c in "${order[@]}"; do
  d="$OUT/src-$c"
  rm -rf "$d"
  git clone -q "$ROOT" "$d"
  git -C "$d" checkout -q "$c"
  start=$(date +%s)
  CCACHE_DISABLE=1 nice -n "$NICE" cmake -S "$d" -B "$d/build" -G Ninja \
    -DCMAKE_BUILD_TYPE=Release > "$OUT/configure-$c.log" 2>&1
  CCACHE_DISABLE=1 nice -n "$NICE" cmake --build "$d/build" -j "$JOBS" \
    > "$OUT/build-$c.log" 2>&1
  secs[$c]=$(( $(date +%s) - start ))
  echo "cold build $c: ${secs[$c]} s (configure + build, -j $JOBS," \
       "$(grep -c '^\[' "$OUT/build-$c.log") steps, load $(cut -d' ' -f1-3 /proc/loadavg))"
  rm -rf "$d"
done
python3 - "$BASE" "${secs[$BASE]}" "$NEW" "${secs[$NEW]}" <<'PY'
import sys
base, b, new, n = sys.argv[1], float(sys.argv[2]), sys.argv[3], float(sys.argv[4])
print(f"cold build {new}/{base}: {n / b:.3f} ({n:.0f} s vs {b:.0f} s); "
      f"target <= 1.0: {'met' if n <= b else 'not met'}")
PY
