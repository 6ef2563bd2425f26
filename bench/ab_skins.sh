#!/usr/bin/env bash
# numerics.skin_follows_dt on against off, one binary, one machine (bench/README.md, "Campaigns";
# bench/RESULTS.md, "Skins that follow the time step"). Runs the campaign FILE with the field as it
# is (default true: "follow") and set to false ("uniform"), alternately, ROUNDS times each; each
# run writes its own table and members under OUT, so none resumes another's. Prints each run's
# wall time and phase lines, then whether every run printed the same member results (the skins
# change when the list is rebuilt, never the trajectories).
#   bench/ab_skins.sh build/cuda/segforce bench/campaign_fig3a_all.toml OUT 2 --batch 512 --batch-particles 40000000
#   bench/ab_skins.sh build/cpu/segforce bench/campaign_mixed_dt_cpu.toml /tmp/ab 2
set -uo pipefail
[ $# -ge 4 ] || { sed -n '2,9p' "$0"; exit 2; }
exe=$1 file=$2 out=$3 rounds=$4
shift 4
[ -x "$exe" ] || { echo "ab_skins.sh: $exe is not an executable" >&2; exit 2; }
[ -f "$file" ] || { echo "ab_skins.sh: no campaign file $file" >&2; exit 2; }
mkdir -p "$out"
out=$(cd "$out" && pwd)
. "$(dirname "${BASH_SOURCE[0]}")/timed_campaign.sh"
dir=$(dirname "$file")
tag=$(basename "$file" .toml)
# The copies sit beside FILE, so that its relative includes resolve; removed on exit.
copies=()
trap 'rm -f "${copies[@]}"' EXIT
variant() {  # $1: follow | uniform, $2: round, $3: the copy to write
  python3 - "$file" "$3" "$1" "$out/$tag-$1-$2.h5" <<'EOF'
import re, sys
src, dst, variant, table = sys.argv[1:]
lines = open(src).read().split("\n")
out, in_campaign, done_output = [], False, False
for line in lines:
    head = re.match(r"\s*\[([^\[\]]+)\]\s*$", line)
    if head:
        in_campaign = head.group(1).strip() == "campaign"
    if in_campaign and not done_output and re.match(r"\s*output\s*=", line):
        line, done_output = 'output = "%s"' % table, True
    if re.match(r"\s*skin_follows_dt\s*=", line):
        continue  # set below
    out.append(line)
if not done_output:
    sys.exit("ab_skins.sh: %s has no output = ... in its [campaign] table" % src)
text = "\n".join(out)
value = "true" if variant == "follow" else "false"
if re.search(r"^\s*\[numerics\]\s*$", text, re.M):
    text = re.sub(r"^(\s*\[numerics\]\s*)$", r"\1\nskin_follows_dt = " + value, text, count=1, flags=re.M)
else:
    text += "\n[numerics]\nskin_follows_dt = %s\n" % value
open(dst, "w").write(text)
EOF
}
for r in $(seq 1 "$rounds"); do
  for v in follow uniform; do
    copy="$dir/.ab_skins_${tag}_${v}_$r.toml"
    copies+=("$copy")
    variant "$v" "$r" "$copy" || exit 1
    log=$out/$tag-$v-$r.log
    timed_campaign "$tag $v round $r" "$log" "$exe" campaign "$copy" -q "$@"
    grep -E '^  m[0-9]+.*(F/\(m_i g\)|mean displacement)' "$log" | sort >"$out/$tag-$v-$r.results"
  done
done
first=$out/$tag-follow-1.results
same=1
for f in "$out"/$tag-*.results; do
  cmp -s "$first" "$f" || { same=0; echo "results differ: $f against $first"; }
done
n=$(wc -l <"$first")
[ "$same" = 1 ] && echo "all $((2 * rounds)) runs printed the same results for $n members"
[ "$same" = 1 ] && [ "$n" -gt 0 ]
