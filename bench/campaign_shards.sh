#!/usr/bin/env bash
# K shards of one campaign at once on the same device: K processes sharing it, as
# `segforce campaign FILE --gpus ...` would start them if they were given one device.
# Prints each shard's batch lines and the wall time of all together (bench/README.md, "Campaigns").
#   bench/campaign_shards.sh EXE CAMPAIGN K OUTDIR [campaign options: --batch 512 ...]
# The campaign's member folder must not hold finished members of an earlier run (they would be
# read, not run): remove it first.
set -uo pipefail
[ $# -ge 4 ] || { sed -n '2,7p' "$0"; exit 2; }
exe=$1 file=$2 k=$3 out=$4
shift 4
mkdir -p "$out"
t0=$(date +%s.%N)
pids=()
for i in $(seq 1 "$k"); do
  "$exe" campaign "$file" --shard "$i/$k" -o "$out/shard-$i-of-$k.h5" -q "$@" >"$out/shard-$i-of-$k.log" 2>&1 &
  pids+=($!)
done
rc=0
for p in "${pids[@]}"; do wait "$p" || rc=$?; done
t1=$(date +%s.%N)
for i in $(seq 1 "$k"); do
  echo "shard $i/$k:"
  grep -E 'phase|^campaign|batch [0-9]|wall' "$out/shard-$i-of-$k.log" | head -12 | sed 's/^/  /'
done
echo "$k shards at once: wall $(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.1f", b - a}') s, rc $rc"
exit "$rc"
