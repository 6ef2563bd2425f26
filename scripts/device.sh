#!/usr/bin/env bash
# Build, test and benchmark on a GPU machine that has no network.
#
#   scripts/device.sh prepare      (here, with network) fills .device/ (git-ignored) with the
#                                  Kokkos source and the header-only .debs the build needs
#   scripts/device.sh stamp        (here, before each device call) writes this checkout's commit
#                                  (with -dirty for uncommitted edits) to .device/commit, which the
#                                  build stamps into the binaries: the GPU machine's copy of the
#                                  tree does not have this checkout's git history
#   scripts/device.sh build        (on the GPU machine) Kokkos for CUDA, then the cuda preset
#   scripts/device.sh test         ctest on the CUDA build
#   scripts/device.sh prebuild NAME [REF]
#                                  (here) builds the CUDA binaries (segforce and the two benches)
#                                  of REF (a commit; default: this tree) and packs them with the
#                                  shared libraries they load, but for the C library, libstdc++,
#                                  libgcc_s and the driver, into .device/prebuilt-NAME.tar.xz; a
#                                  device call then skips its 3-4 minute build (see "unpack")
#   scripts/device.sh unpack       (there) unpacks every .device/prebuilt-*.tar.xz into
#                                  .device/prebuilt/NAME/ and fails unless each binary starts
#                                  (--version, --help); run .device/prebuilt/NAME/segforce
#   scripts/device.sh ab OUT [ROUNDS] [FILE...]
#                                  (there) one call's A/B of two prebuilt binaries: unpack, then
#                                  bench/ab_campaign.sh with A = .device/prebuilt/base/segforce and
#                                  B = .device/prebuilt/head/segforce (SEGFORCE_AB_A, SEGFORCE_AB_B
#                                  override), ROUNDS (2) rounds of each FILE
#                                  (bench/campaign_fig3a_all.toml), cut at SEGFORCE_DEADLINE (570 s);
#                                  the runs' logs and a summary into OUT (at most 8 files there)
#   scripts/device.sh bench OUT    benchmarks, JSON records into OUT
#   scripts/device.sh all OUT [SIZES]  build, benchmarks (packing at each size, default
#                                  1e4 1e5 1e6), then the tests; logs and JSON into OUT.
#                                  Switches (environment): SEGFORCE_DEADLINE (s, 570),
#                                  SEGFORCE_BATCHES ("64 256": batches of 1e4 systems),
#                                  SEGFORCE_TESTS (1) / SEGFORCE_TESTS_FIRST (0) /
#                                  SEGFORCE_TEST_TIMEOUT (300), SEGFORCE_TEST_JOBS (2; the
#                                  tests hold one device lock and run one at a time), SEGFORCE_NCU (0),
#                                  SEGFORCE_SAVE_BUILD (0), SEGFORCE_SKIP_BUILD (0),
#                                  SEGFORCE_CAMPAIGN (0: 1 runs the Fig. 3a batch benchmark
#                                  of bench/README.md, batched and one by one, after the build;
#                                  SEGFORCE_CAMPAIGN_VARIANTS="_ _pairs _skin25 _rest" runs the batched
#                                  bench with each variant file bench/campaign_fig3a<v>.toml;
#                                  SEGFORCE_CAMPAIGN_SINGLE (1: also one by one);
#                                  SEGFORCE_CAMPAIGN_SHARDS="2 4": the batched bench again as K
#                                  shards at once on device 0, K processes sharing the card;
#                                  SEGFORCE_MPS=1: those again under an MPS daemon of this user,
#                                  if the machine has nvidia-cuda-mps-control)
#                                  SIZES "none": no packing benchmark.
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
    "$0" stamp
    ;;
  stamp)
    mkdir -p "$bundle"
    commit=$(git rev-parse --short=12 HEAD)
    [ -z "$(git status --porcelain --untracked-files=no)" ] || commit=$commit-dirty
    echo "$commit" >"$bundle/commit"
    echo "[device] $bundle/commit: $commit"
    ;;
  build)
    export SEGFORCE_JOBS=${SEGFORCE_JOBS:-$(nproc)}
    scripts/setup.sh --cuda --no-apt --from-bundle "$bundle"
    prefix_root=${SEGFORCE_CACHE:-$HOME/.cache/segforce}/bundle-root/usr
    stamp=
    [ ! -f "$bundle/commit" ] || stamp=$(cat "$bundle/commit")
    cmake --preset cuda -DCMAKE_PREFIX_PATH="$prefix_root" -DCMAKE_POLICY_VERSION_MINIMUM=3.5 \
      -DSEGFORCE_GIT_COMMIT_OVERRIDE="$stamp" -DCMAKE_CXX_COMPILER="$(scripts/setup.sh --cuda --print-prefix)/bin/nvcc_wrapper" \
      -DGTest_DIR="$prefix_root/lib/x86_64-linux-gnu/cmake/GTest"
    cmake --build build/cuda -j "$SEGFORCE_JOBS"
    ;;
  test)
    ctest --test-dir build/cuda --output-on-failure -E '\.t1$' "$@"
    ;;
  prebuild)
    # The CUDA build compiles without a GPU (CI does it); sm_90 code built here runs on the H100
    # and H200. The GPU machines seen so far run a newer distribution (Ubuntu 24.04, glibc 2.39),
    # so their own C library, libstdc++ and libgcc_s (backward compatible) are used, and every
    # other library the binaries load travels with them. A REF is built with this tree's Kokkos
    # (scripts/setup.sh and its patches as they are here), so that an A/B differs only in
    # segforce's own code.
    name=${1:?prebuild NAME [REF]}
    ref=${2:-}
    case "$name" in
      [.-]*|*[!A-Za-z0-9_.-]*) echo "prebuild: NAME in letters, digits, '.', '_', '-', not starting with '.' or '-'" >&2; exit 2 ;;
    esac
    src=$root
    if [ -n "$ref" ]; then
      commit=$(git rev-parse --short=12 "$ref^{commit}")
      src=${TMPDIR:-/tmp}/segforce-prebuild-$name
      rm -rf "$src"
      mkdir -p "$src"
      git archive "$ref" | tar -x -C "$src"
      stamp=$commit  # the copy has no git history
    else
      "$0" stamp >/dev/null
      commit=$(cat "$bundle/commit")
      stamp=  # empty: CMake stamps the checkout's own commit (and clears an override left in its cache)
    fi
    export SEGFORCE_JOBS=${SEGFORCE_JOBS:-$(nproc)}
    scripts/setup.sh --cuda >/dev/null
    wrapper="$(scripts/setup.sh --cuda --print-prefix)/bin/nvcc_wrapper"
    (cd "$src" && cmake --preset cuda -DSEGFORCE_GIT_COMMIT_OVERRIDE="$stamp" -DCMAKE_CXX_COMPILER="$wrapper" \
      -DSEGFORCE_BENCH=ON >/dev/null &&
      cmake --build build/cuda -j "$SEGFORCE_JOBS" --target segforce segforce_bench segforce_bench_phase_b)
    stage=$(mktemp -d)
    trap 'rm -rf "$stage"' EXIT
    dest=$stage/$name
    mkdir -p "$dest/lib"
    cp "$src/build/cuda/segforce" "$src/build/cuda/bench/segforce_bench" "$src/build/cuda/bench/segforce_bench_phase_b" "$dest/"
    # libcuda.so.1 is the driver's: not found here (no GPU), found there. Anything else not found
    # would be missing there too.
    deps=$(for exe in "$dest"/segforce*; do ldd "$exe"; done)
    missing=$(awk '/not found/ && $1 != "libcuda.so.1" {print $1}' <<<"$deps" | sort -u)
    [ -z "$missing" ] || { echo "prebuild: libraries not found here: $missing" >&2; exit 1; }
    awk '/=> \//{print $3}' <<<"$deps" | sort -u | while read -r lib; do
      case "$(basename "$lib")" in
        libc.so*|libm.so*|libmvec.so*|libpthread.so*|libdl.so*|librt.so*|libresolv.so*|libutil.so*|libnsl.so*) ;;
        libanl.so*|libnss_*|libthread_db*|libBrokenLocale*|libc_malloc_debug*|libmemusage*|libpcprofile*) ;;
        ld-linux*|libstdc++.so*|libgcc_s.so*|libcuda.so*) ;;
        *) cp -L "$lib" "$dest/lib/" ;;
      esac
    done
    echo "$commit" >"$dest/commit"
    tar -cJf "$bundle/prebuilt-$name.tar.xz" -C "$stage" "$name"
    echo "[device] $bundle/prebuilt-$name.tar.xz: $commit, $(du -h "$bundle/prebuilt-$name.tar.xz" | cut -f1)" \
      "($(ls "$dest/lib" | wc -l) libraries)"
    ;;
  unpack)
    # Each binary is checked by a run that loads every library it needs: --version for segforce
    # (answered before Kokkos or the device start, so the driver is not checked here), --help for
    # the benches.
    mkdir -p "$bundle/prebuilt"
    for t in "$bundle"/prebuilt-*.tar.xz; do
      [ -f "$t" ] || { echo "unpack: no $bundle/prebuilt-*.tar.xz" >&2; exit 1; }
      name=$(basename "$t" .tar.xz)
      name=${name#prebuilt-}
      rm -rf "${bundle:?}/prebuilt/$name"
      tar -xJf "$t" -C "$bundle/prebuilt"
      d=$bundle/prebuilt/$name
      for exe in segforce segforce_bench segforce_bench_phase_b; do
        mv "$d/$exe" "$d/.$exe"
        printf '#!/bin/sh\nd=$(dirname "$(readlink -f "$0")")\nLD_LIBRARY_PATH="$d/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" exec "$d/.%s" "$@"\n' \
          "$exe" >"$d/$exe"
        chmod +x "$d/$exe"
        flag=--help
        [ "$exe" = segforce ] && flag=--version
        v=$("$d/$exe" "$flag" 2>&1) || { echo "unpack: $d/$exe $flag failed:" >&2; echo "$v" | tail -5 >&2; exit 1; }
        if [ "$exe" = segforce ]; then version=$(head -1 <<<"$v"); fi
      done
      echo "[device] $d: $version"
    done
    ;;
  ab)
    out=${1:?ab OUT [ROUNDS] [FILE...]}
    rounds=${2:-2}
    shift $(($# < 2 ? $# : 2))
    files=("$@")
    [ ${#files[@]} -gt 0 ] || files=(bench/campaign_fig3a_all.toml)
    mkdir -p "$out"
    t0=$(date +%s)
    (nvidia-smi || true) >"$out/device.txt" 2>&1
    if ls "$bundle"/prebuilt-*.tar.xz >/dev/null 2>&1; then "$0" unpack | tee -a "$out/summary.txt"; fi
    a=${SEGFORCE_AB_A:-$bundle/prebuilt/base/segforce}
    b=${SEGFORCE_AB_B:-$bundle/prebuilt/head/segforce}
    left=$((${SEGFORCE_DEADLINE:-570} - $(date +%s) + t0))
    # ab_campaign.sh writes <file>-<a|b>-<round>.log: 2 x ROUNDS x files of them, the summary
    # and device.txt must stay within the 8 files a call brings back.
    logs=$((2 * rounds * ${#files[@]}))
    [ "$logs" -le 6 ] || { echo "ab: $logs logs would not all come back (at most 6): fewer rounds or files" >&2; exit 2; }
    rc=0
    SEGFORCE_AB_B=$b timeout "$left" bench/ab_campaign.sh "$a" "$out" "$rounds" "${files[@]}" 2>&1 |
      tee -a "$out/summary.txt" || rc=$?
    echo "ab: done at $(($(date +%s) - t0)) s (rc $rc; 124: cut at the deadline)" | tee -a "$out/summary.txt"
    exit "$rc"
    ;;
  bench)
    out=${1:-bench-out}
    mkdir -p "$out"
    for n in 10000 100000 1000000; do
      build/cuda/bench/segforce_bench --n "$n" --json "$out/packing-$n.json" || true
    done
    ;;
  all)
    # Everything in one call, under a deadline (SEGFORCE_DEADLINE s, default 570):
    # build; optionally the build folder as a tarball (SEGFORCE_SAVE_BUILD=1), so that a later
    # call can run without building; copy bandwidth; batches of SEGFORCE_BATCHES systems of 1e4;
    # ncu on the 1e5 packing if SEGFORCE_NCU=1; packing at each size (largest last); the tests
    # if SEGFORCE_TESTS=1 (default), last or, with SEGFORCE_TESTS_FIRST=1, first.
    # SEGFORCE_SKIP_BUILD=1 uses build/cuda as it is.
    out=${1:?output folder}
    shift
    sizes=${*:-10000 100000 1000000}
    [ "$sizes" != none ] || sizes=
    mkdir -p "$out"
    t0=$(date +%s)
    deadline=${SEGFORCE_DEADLINE:-570}
    elapsed() { echo $(($(date +%s) - t0)); }
    left() { echo $((deadline - $(date +%s) + t0)); }
    capped() {  # capped SECONDS CMD...: runs CMD for at most SECONDS and what the deadline leaves
      local cap=$1
      shift
      local l
      l=$(left)
      [ "$l" -gt 10 ] || { echo "skipped (deadline): $*"; return 124; }
      [ "$cap" -lt "$l" ] || cap=$((l - 5))
      timeout "$cap" "$@"
    }
    bench=build/cuda/bench/segforce_bench
    (nvidia-smi || true) >"$out/device.txt" 2>&1
    if [ "${SEGFORCE_SKIP_BUILD:-0}" != 1 ]; then
      "$0" build >"$out/build.log" 2>&1 || { echo "build failed after $(elapsed) s"; tail -30 "$out/build.log"; exit 1; }
      echo "build: $(elapsed) s"
    fi
    if [ "${SEGFORCE_SAVE_BUILD:-0}" = 1 ]; then
      tar -cJf "$out/build-cuda.tar.xz" --exclude='*.o' --exclude='*.a' build/cuda
      echo "build tarball: $(du -h "$out/build-cuda.tar.xz" | cut -f1) at $(elapsed) s"
    fi
    run_tests() {
      [ "${SEGFORCE_TESTS:-1}" = 1 ] || return 0
      capped "${SEGFORCE_TEST_TIMEOUT:-300}" "$0" test -j"${SEGFORCE_TEST_JOBS:-2}" >"$out/test.log" 2>&1
      echo "tests: rc $? at $(elapsed) s"
      grep -E 'tests passed|Failed|\*\*\*|Not Run' "$out/test.log" | tail -25
    }
    run_campaign() {  # the Fig. 3a batch benchmark (bench/README.md, "Campaigns")
      [ "${SEGFORCE_CAMPAIGN:-0}" = 1 ] || return 0
      local exe=build/cuda/segforce
      sed 's#out/bench/fig3a.h5#out/bench/fig3a_single.h5#' bench/campaign_fig3a.toml >bench/campaign_fig3a_single.toml
      local v
      for v in ${SEGFORCE_CAMPAIGN_VARIANTS:-_}; do  # _: bench/campaign_fig3a.toml; _pairs, _skin25: its variants
        [ "$v" = _ ] && v=
        capped 300 "$exe" campaign "bench/campaign_fig3a$v.toml" --batch 512 --batch-particles 40000000 -q \
          >"$out/campaign-batched$v.log" 2>&1
        echo "campaign batched$v: rc $? at $(elapsed) s"
        grep -E 'phase|^campaign|batch [0-9]' "$out/campaign-batched$v.log" | head -20
      done
      shards() {  # shards TAG: the batched bench as K shards at once, for each K
        local k
        for k in ${SEGFORCE_CAMPAIGN_SHARDS:-}; do
          rm -rf out/bench
          capped 300 bench/campaign_shards.sh "$exe" bench/campaign_fig3a.toml "$k" "$out/$1shards-$k" \
            --batch 512 --batch-particles 40000000
          echo "campaign as $k shards at once ($1): rc $? at $(elapsed) s"
        done
      }
      shards plain-
      if [ "${SEGFORCE_MPS:-0}" = 1 ]; then
        . bench/mps.sh
        if mps_start "$out/mps-pipe" "$out/mps-log"; then
          shards mps-
          mps_stop
        fi
      fi
      if [ "${SEGFORCE_CAMPAIGN_SINGLE:-1}" = 1 ]; then
        capped 150 "$exe" campaign bench/campaign_fig3a_single.toml --batch 1 --shard 1/55 -q \
          >"$out/campaign-single.log" 2>&1
        echo "campaign one by one: rc $? at $(elapsed) s"
        grep -E 'phase|^campaign|batch [0-9]' "$out/campaign-single.log" | head -20
      fi
      tar -cf "$out/campaign-tables.tar" $(find out/bench -maxdepth 1 -name "*.h5") 2>/dev/null || true
    }
    [ "${SEGFORCE_TESTS_FIRST:-0}" != 1 ] || run_tests
    run_campaign
    capped 60 "$bench" --copy-bandwidth --json "$out/bandwidth.json" >>"$out/bench.log" 2>&1
    grep 'copy bandwidth' "$out/bench.log" || true
    for s in ${SEGFORCE_BATCHES:-}; do
      capped 200 "$bench" --n 10000 --systems "$s" --json "$out/batch-$s.json" >>"$out/bench.log" 2>&1
      echo "bench batch $s x 1e4: rc $? at $(elapsed) s"
    done
    if [ "${SEGFORCE_NCU:-0}" = 1 ] && command -v ncu >/dev/null; then
      # Kokkos kernels are named after the lambda's enclosing function in the demangled name; the
      # force kernel is a functor, GatherForces (ncu matched no kernel with compute_forces).
      # Skip the settling (about 6200 steps at 1e5) so that the kernels seen run on the packing.
      for k in GatherForces kick_drift build_neighbor_list; do
        skip=7000
        [ "$k" = build_neighbor_list ] && skip=10  # rebuilds are rare: an early one
        capped 90 ncu --clock-control none --kernel-name-base demangled -k "regex:$k" --launch-skip "$skip" \
          --launch-count 1 --section SpeedOfLight --section MemoryWorkloadAnalysis \
          "$bench" --n 100000 --steps 1000 --no-phases >>"$out/ncu.txt" 2>&1
        echo "ncu $k: rc $? at $(elapsed) s"
      done
    fi
    for n in $sizes; do
      capped $((60 + n / 20000)) "$bench" --n "$n" --json "$out/packing-$n.json" >>"$out/bench.log" 2>&1
      echo "bench n=$n: rc $? at $(elapsed) s"
    done
    grep -E '^(systems|particle-steps|device memory|phases|  [a-z])' "$out/bench.log" | grep -v '^  settle' || true
    [ "${SEGFORCE_TESTS_FIRST:-0}" = 1 ] || run_tests
    ;;
  *)
    awk 'NR > 1 && /^set -euo/ {exit} NR > 1' "$0"
    exit 2
    ;;
esac
