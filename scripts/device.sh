#!/usr/bin/env bash
# Build, test and benchmark on a GPU machine that has no network.
#
#   scripts/device.sh prepare      (here, with network) fills .device/ (git-ignored) with the
#                                  Kokkos source and the header-only .debs the build needs
#   scripts/device.sh build        (on the GPU machine) Kokkos for CUDA, then the cuda preset
#   scripts/device.sh test         ctest on the CUDA build
#   scripts/device.sh bench OUT    benchmarks, JSON records into OUT
#   scripts/device.sh all OUT [SIZES]  build, benchmarks (packing at each size, default
#                                  1e4 1e5 1e6), then the tests; logs and JSON into OUT
#
# The GPU machine is expected to have nvcc at /usr/local/cuda, CMake, g++, HDF5 and Eigen
# (see bench/README.md); everything else travels in .device/.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
bundle=$root/.device
cmd=${1:-}
shift || true

case "$cmd" in
  prepare)
    scripts/setup.sh --no-apt --bundle "$bundle"
    ;;
  build)
    export SEGFORCE_JOBS=${SEGFORCE_JOBS:-$(nproc)}
    scripts/setup.sh --cuda --no-apt --from-bundle "$bundle"
    prefix_root=${SEGFORCE_CACHE:-$HOME/.cache/segforce}/bundle-root/usr
    cmake --preset cuda -DCMAKE_PREFIX_PATH="$prefix_root" -DCMAKE_POLICY_VERSION_MINIMUM=3.5 \
      -DGTest_DIR="$prefix_root/lib/x86_64-linux-gnu/cmake/GTest"
    cmake --build build/cuda -j "$SEGFORCE_JOBS"
    ;;
  test)
    ctest --test-dir build/cuda --output-on-failure -E '\.t1$' "$@"
    ;;
  bench)
    out=${1:-bench-out}
    mkdir -p "$out"
    for n in 10000 100000 1000000; do
      build/cuda/bench/segforce_bench --n "$n" --json "$out/packing-$n.json" || true
    done
    ;;
  all)
    out=${1:?output folder}
    shift
    sizes=${*:-10000 100000 1000000}
    mkdir -p "$out"
    t0=$(date +%s)
    elapsed() { echo $(($(date +%s) - t0)); }
    (nvidia-smi || true) >"$out/device.txt" 2>&1
    "$0" build >"$out/build.log" 2>&1 || { echo "build failed after $(elapsed) s"; tail -30 "$out/build.log"; exit 1; }
    echo "build: $(elapsed) s"
    for n in $sizes; do
      # a cap per size so that one slow size cannot eat the call
      timeout $((60 + n / 20000)) build/cuda/bench/segforce_bench --n "$n" --json "$out/packing-$n.json" \
        >>"$out/bench.log" 2>&1
      echo "bench n=$n: rc $? at $(elapsed) s"
    done
    grep -E '^(systems|device|packing|timed|particle-steps|phases|  [a-z])' "$out/bench.log" | grep -v '^  settle' | head -60 || true
    timeout "${SEGFORCE_TEST_TIMEOUT:-300}" "$0" test -j8 >"$out/test.log" 2>&1
    echo "tests: rc $? at $(elapsed) s"
    tail -25 "$out/test.log"
    ;;
  *)
    sed -n '2,14p' "$0"
    exit 2
    ;;
esac
