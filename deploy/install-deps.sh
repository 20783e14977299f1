#!/usr/bin/env bash
# Installs every build and test dependency of mtmarl from Debian 12 packages.
# Idempotent: packages already present are left alone; prints what it did.
# Uses sudo only when not root.
set -euo pipefail

PACKAGES=(
  # Toolchain
  build-essential cmake ninja-build ccache pkg-config git clang-format clang-tidy
  # RPC and serialisation
  libgrpc++-dev libgrpc-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  # Training core: LibTorch 1.13 (CPU) on OpenBLAS with OpenMP (netlib is ~10x slower)
  libtorch-dev libopenblas0-openmp libopenblas-openmp-dev
  # Storage, common libraries
  libsqlite3-dev sqlite3 libabsl-dev libyaml-cpp-dev libcli11-dev nlohmann-json3-dev
  libfmt-dev libzstd-dev libssl-dev prometheus-cpp-dev
  # mtcoord's web console (server/console/): CivetWeb's C++ API
  libcivetweb-dev
  # Rendering and plots
  libgif-dev libpng-dev gnuplot-nox
  # Tests and benchmarks
  googletest libgtest-dev libgmock-dev libbenchmark-dev python3 python3-numpy python3-zarr
  python3-yaml
  # The web console's browser test (tests/e2e/console_browser_e2e_test.cc): headless Chromium
  chromium
  # The TLS / mTLS tests make their self-signed certificates with the openssl CLI
  openssl
  # Benchmark peer (bench/peers/sable_peer.py): Debian's PyTorch 1.13
  python3-torch
  # Deploy tests: a live single-node Slurm (deploy/slurm/single-node.sh)
  slurmctld slurmd slurm-client munge
  # Fuzzing (tests/reliability/fuzz/run.sh): clang with libFuzzer + sanitizer runtimes
  clang libclang-rt-14-dev
  # Flashbax vault import/export (worker/data/vault/): gzip and blosc (lz4) zarr chunks
  zlib1g-dev libblosc-dev
)

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages already installed"
else
  echo "install-deps: installing ${#missing[@]} package(s): ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
  echo "install-deps: installed ${missing[*]}"
fi

# LibTorch must run on OpenBLAS: check which library libblas.so.3 resolves to.
blas=$(readlink -f "$(/sbin/ldconfig -p | awk '/libblas\.so\.3 .*x86-64/{print $NF; exit}')" || true)
case "$blas" in
  *openblas*) echo "install-deps: libblas.so.3 -> $blas (OpenBLAS)" ;;
  *)
    echo "install-deps: libblas.so.3 resolves to '$blas', not OpenBLAS; selecting OpenBLAS"
    alt=$(update-alternatives --list libblas.so.3-x86_64-linux-gnu 2>/dev/null | grep openblas | grep -m1 openmp || true)
    if [ -z "$alt" ]; then
      echo "install-deps: error: no OpenBLAS alternative for libblas.so.3; install libopenblas0-openmp" >&2
      exit 1
    fi
    $SUDO update-alternatives --set libblas.so.3-x86_64-linux-gnu "$alt"
    echo "install-deps: libblas.so.3 -> $alt"
    ;;
esac
