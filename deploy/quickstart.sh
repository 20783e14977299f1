#!/usr/bin/env bash
# The README's two commands:
#   deploy/quickstart.sh        the main job: install, build, start the local
#                               cluster, run examples/quickstart.yaml, print results
#   deploy/quickstart.sh test   install, build, run the test suite (what CI runs)
# Environment: MTMARL_BUILD_DIR (default build), MTMARL_JOBS (default nproc),
# MTMARL_TEST_LABELS (ctest -L regex, default 'unit|integration').
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${MTMARL_BUILD_DIR:-$ROOT/build}
JOBS=${MTMARL_JOBS:-$(nproc)}
MODE=${1:-run}

step() { printf '\n==> %s\n' "$*"; }

build() {
  step "Installing dependencies (Debian 12 packages)"
  "$ROOT/deploy/install-deps.sh"
  step "Configuring ($BUILD)"
  local generator=()
  command -v ninja >/dev/null && generator=(-G Ninja)
  cmake -S "$ROOT" -B "$BUILD" "${generator[@]}" -DCMAKE_BUILD_TYPE=Release >/dev/null
  step "Building with $JOBS jobs"
  local start=$SECONDS
  cmake --build "$BUILD" -j "$JOBS"
  echo "build: $((SECONDS - start)) s"
}

case "$MODE" in
  test)
    build
    step "Running tests (labels: ${MTMARL_TEST_LABELS:-unit|integration})"
    cd "$BUILD"
    ctest -L "${MTMARL_TEST_LABELS:-unit|integration}" -j "$JOBS" --output-on-failure \
      --timeout 900
    ;;
  run)
    build
    exec "$ROOT/deploy/local/run-quickstart.sh" "$BUILD"
    ;;
  *)
    echo "usage: deploy/quickstart.sh [test]" >&2
    exit 2
    ;;
esac
