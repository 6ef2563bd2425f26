# Sourced by bench/ab_campaign.sh and bench/ab_skins.sh: one timed campaign run.
#   timed_campaign LABEL LOG EXE ARG...
# runs EXE ARG... with its output in LOG, prints "LABEL: rc N, S s" (wall time) and the log's
# phase and campaign lines, and returns the run's exit status.
timed_campaign() {
  local label=$1 log=$2
  shift 2
  local t0 t1 rc
  t0=$(date +%s.%N)
  "$@" >"$log" 2>&1
  rc=$?
  t1=$(date +%s.%N)
  echo "$label: rc $rc, $(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.1f", b - a}') s"
  grep -E '^  phase|^campaign' "$log" | sed 's/^/    /'
  return "$rc"
}
