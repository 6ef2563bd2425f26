#!/usr/bin/env bash
# A against B on the GPU machine, in one call: builds the `segforce` binary of another commit
# (a `git archive` tarball made here and carried in .device/) beside this tree's build/cuda, then
# runs each campaign bench with both binaries in turn, ROUNDS times, so that the two are timed on
# the same card minutes apart (bench/README.md, "Campaigns").
#   here:  git archive COMMIT | gzip > .device/base.tar.gz
#   there: scripts/device.sh build && bench/ab_campaign.sh .device/base.tar.gz OUT ROUNDS FILE...
# Or with binaries built here (scripts/device.sh prebuild NAME REF, then unpack there): A is an
# executable instead of a tarball, and SEGFORCE_AB_B names B's (default build/cuda/segforce):
#   there: scripts/device.sh unpack && SEGFORCE_AB_B=.device/prebuilt/head/segforce \
#            bench/ab_campaign.sh .device/prebuilt/base/segforce OUT ROUNDS FILE...
# Each run's log goes to OUT/<file>-<a|b>-<round>.log; a summary line per run is printed.
# SEGFORCE_AB_ARGS_A and SEGFORCE_AB_ARGS_B: more arguments for A's and B's runs (word-split), e.g.
# one binary as both, the lids kept apart (the old default ratio) against together (the default 4):
#   SEGFORCE_AB_B=.device/prebuilt/head/segforce SEGFORCE_AB_ARGS_A="--batch-speed-ratio 1.5" \
#     bench/ab_campaign.sh .device/prebuilt/head/segforce OUT 2 bench/campaign_fig3a_all.toml
set -uo pipefail
[ $# -ge 4 ] || { sed -n '2,16p' "$0"; exit 2; }
tarball=$1 out=$2 rounds=$3
shift 3
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
. "$root/bench/timed_campaign.sh"
mkdir -p "$out"
b=${SEGFORCE_AB_B:-$root/build/cuda/segforce}
[ -f "$tarball" ] || { echo "ab_campaign.sh: A, $tarball, is neither an executable nor a tarball" >&2; exit 2; }
if [ -x "$tarball" ]; then
  a=$tarball
else
  base=${SEGFORCE_AB_BASE:-/tmp/segforce-base}
  mkdir -p "$base"
  tar -xzf "$tarball" -C "$base"
  prefix_root=${SEGFORCE_CACHE:-$HOME/.cache/segforce}/bundle-root/usr
  # git archive puts the commit in the tarball's header; the base build is stamped with it (where
  # the machine has git: the H100 of 2026-12-22 had none, and the base printed "unknown").
  base_commit=$(gzip -dc "$tarball" | git get-tar-commit-id 2>/dev/null | cut -c1-12)
  (cd "$base" && cmake --preset cuda -DCMAKE_PREFIX_PATH="$prefix_root" -DCMAKE_POLICY_VERSION_MINIMUM=3.5 \
    -DSEGFORCE_GIT_COMMIT_OVERRIDE="$base_commit" \
    -DCMAKE_CXX_COMPILER="$("$root"/scripts/setup.sh --cuda --print-prefix)/bin/nvcc_wrapper" \
    -DGTest_DIR="$prefix_root/lib/x86_64-linux-gnu/cmake/GTest" >"$out/base-configure.log" 2>&1 &&
    cmake --build build/cuda -j "$(nproc)" --target segforce >"$out/base-build.log" 2>&1) ||
    { echo "base build failed"; tail -20 "$out/base-build.log"; exit 1; }
  a=$base/build/cuda/segforce
fi
[ -x "$b" ] || { echo "ab_campaign.sh: B, $b, is not an executable (SEGFORCE_AB_B)" >&2; exit 2; }
read -r -a args_a <<<"${SEGFORCE_AB_ARGS_A:-}"
read -r -a args_b <<<"${SEGFORCE_AB_ARGS_B:-}"
echo "A: $("$a" --version 2>&1 | head -1)${args_a[*]:+ with ${args_a[*]}}"
echo "B: $("$b" --version 2>&1 | head -1)${args_b[*]:+ with ${args_b[*]}}"
for r in $(seq 1 "$rounds"); do
  for file in "$@"; do
    tag=$(basename "$file" .toml)
    for side in a b; do
      exe=$a extra=("${args_a[@]}")
      [ "$side" = b ] && exe=$b extra=("${args_b[@]}")
      rm -rf out/bench
      timed_campaign "$tag $side round $r" "$out/$tag-$side-$r.log" \
        "$exe" campaign "$file" --batch 512 --batch-particles 40000000 -q "${extra[@]}"
    done
  done
done
