#!/usr/bin/env bash
# One device call's timing of the Fig. 3a bench's two batch layouts, each with one process and with
# two workers under MPS, all with one binary, so that the four are timed on the same card minutes
# apart (bench/RESULTS.md, session 22):
#   apart     --batch-speed-ratio 1.5: the lids of 1.5, 3 and 6 m/s in batches of their own
#   together  the default ratio (4): one batch, the faster lids' skins larger
#   *-mps2    the same as --gpus 1 --workers-per-gpu 2 under an MPS daemon of this user (pipe and
#             log folders under /tmp; the card's compute mode is left as it is)
#
#   there: scripts/device.sh unpack && bench/layout_mps.sh .device/prebuilt/head/segforce OUT [ROUNDS]
#
# Round r runs apart, together, together-mps2, apart-mps2 (the last only in round 1, to keep the
# call under its limit), or the runs SEGFORCE_LAYOUT_RUNS names, in its order; a run that could not end before SEGFORCE_DEADLINE (s, default 560, counted
# from this script's start) is skipped. Each run's log and its workers' logs go into
# OUT/logs.tar.gz, the summary lines to stdout.
set -uo pipefail
[ $# -ge 2 ] || { sed -n '2,15p' "$0"; exit 2; }
exe=$1 out=$2 rounds=${3:-2}
file=${SEGFORCE_LAYOUT_FILE:-bench/campaign_fig3a_all.toml}
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
. "$root/bench/timed_campaign.sh"
t0=$(date +%s)
deadline=${SEGFORCE_DEADLINE:-560}
logs=$out/logs
mkdir -p "$logs"
echo "binary: $("$exe" --version 2>&1 | head -1); file: $file"

. "$root/bench/mps.sh"
mps_dir=/tmp/segforce-mps

last=0  # the previous run's wall time: the next is skipped unless about that much time is left
run() {
  local label=$1
  shift
  local now
  now=$(date +%s)
  if [ $((now - t0 + last + last / 5)) -gt "$deadline" ]; then
    echo "$label: skipped, $((deadline - now + t0)) s left of the deadline"
    return 0
  fi
  rm -rf out/bench
  timed_campaign "$label" "$logs/$label.log" "$exe" campaign "$file" --batch 512 --batch-particles 40000000 -q "$@"
  last=$(($(date +%s) - now))
  for w in out/bench/*.log; do
    [ -f "$w" ] && cp "$w" "$logs/$label-$(basename "$w")"
  done
  return 0
}
run_mps() {
  local label=$1
  shift
  rm -rf "$mps_dir/log"  # each run's control.log its own
  if mps_start "$mps_dir/pipe" "$mps_dir/log"; then
    run "$label" --gpus 1 --workers-per-gpu 2 "$@"
    mps_stop
    cp "$mps_dir/log/control.log" "$logs/mps-control-$label.log" 2>/dev/null || true
  fi
}

for r in $(seq 1 "$rounds"); do
  runs=${SEGFORCE_LAYOUT_RUNS:-apart together together-mps2}
  [ "$r" = 1 ] && [ -z "${SEGFORCE_LAYOUT_RUNS:-}" ] && runs="$runs apart-mps2"
  for name in $runs; do
    case "$name" in
      apart) run "apart-$r" --batch-speed-ratio 1.5 ;;
      together) run "together-$r" ;;
      together-mps2) run_mps "together-mps2-$r" ;;
      apart-mps2) run_mps "apart-mps2-$r" --batch-speed-ratio 1.5 ;;
      *) echo "layout_mps.sh: SEGFORCE_LAYOUT_RUNS: no run '$name' (apart, together, together-mps2, apart-mps2)" >&2; exit 2 ;;
    esac
  done
done
tar -czf "$out/logs.tar.gz" -C "$out" logs && rm -rf "$logs"
echo "layout_mps: done at $(($(date +%s) - t0)) s"
