#!/usr/bin/env bash
# Reruns the measurement of issue 16 (item 10) with one command:
#
#   docs/results/fidelity-cpu/run.sh [OUT_DIR]
#
# 1. builds the commit before issue 16 ($BEFORE) in a temporary git worktree
#    and runs lbf-before.yaml and rware-before.yaml on a local cluster of that
#    build (the defaults before this issue);
# 2. runs lbf-after.yaml and rware-after.yaml on a local cluster of this
#    checkout's build (this issue's defaults, and items 2, 4, 5 changed alone);
# 3. writes OUT_DIR/results-{before,after}.json (mtctl results --raw, every
#    split) and OUT_DIR/summary.md (summarize.py: mean normalised test return
#    per env, algorithm and variant over 3 seeds, with the difference to the
#    defaults).
#
# Cost: 2 envs x 2 algorithms x 3 seeds x (1 + 4) variants = 60 train jobs at
# CPU scale; on a dedicated 2-core machine several hours (the LBF
# task-diversity record took 2 h for 30 train jobs under load). Needs no
# network and no GPU (gpu-queue workers train on the CPU).
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../../.." && pwd)"
OUT="${1:-$REPO/build/fidelity-cpu}"
BEFORE="${BEFORE:-c12464c}"   # the last commit before issue 16's changes
JOBS="${JOBS:-2}"
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"

build() {  # build SRC_DIR: configures and builds the binaries a local cluster needs
  cmake -S "$1" -B "$1/build" -G Ninja -DCMAKE_BUILD_TYPE=Release > "$OUT/cmake-$(basename "$1").log"
  cmake --build "$1/build" -j"$JOBS" --target mtctl mtcoord mtworker
}

run_sweeps() {  # run_sweeps SRC_DIR LABEL FILE...
  local src="$1" label="$2"; shift 2
  local ctl="$src/build/bin/mtctl"
  export MTCTL_DATA_DIR="$OUT/cluster-$label"
  (cd "$src" && "$ctl" up --cpu-workers 1 --gpu-workers 1)
  trap '(cd "$src" && "$ctl" down) || true' RETURN
  for f in "$@"; do
    (cd "$src" && "$ctl" submit "$f" --wait)
  done
  (cd "$src" && "$ctl" --format json results --raw --split all) > "$OUT/results-$label.json"
  (cd "$src" && git rev-parse HEAD) > "$OUT/commit-$label.txt"
}

# 1. Before: a worktree of $BEFORE (the sweep files are copied in: that commit
#    has no docs/results/fidelity-cpu).
WT="$OUT/src-before"
if [ ! -d "$WT" ]; then git -C "$REPO" worktree add --detach "$WT" "$BEFORE"; fi
build "$WT"
run_sweeps "$WT" before "$HERE/lbf-before.yaml" "$HERE/rware-before.yaml"

# 2. After: this checkout.
build "$REPO"
run_sweeps "$REPO" after "$HERE/lbf-after.yaml" "$HERE/rware-after.yaml"

# 3. Summary.
python3 "$HERE/summarize.py" "$OUT/results-before.json" "$OUT/results-after.json" \
  --before-commit "$(cat "$OUT/commit-before.txt")" --after-commit "$(cat "$OUT/commit-after.txt")" \
  > "$OUT/summary.md"
echo "wrote $OUT/summary.md"
