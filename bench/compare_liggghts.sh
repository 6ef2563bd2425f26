#!/usr/bin/env bash
# segforce vs LIGGGHTS on the same settled packing, end to end:
#   1. segforce_bench settles a packing of N mobile spheres and writes it as a data file,
#   2. segforce_bench --read-data times it on 1 and on 2 OpenMP threads,
#   3. LIGGGHTS (bench/liggghts/in.packing, 1 MPI rank / 1 core) times the same state,
# each REPEAT times; the best of each is reported with the LIGGGHTS ratio. All codes run the
# same WARMUP untimed steps, then STEPS timed ones, with a thermo/diagnostics pass every 100.
# segforce runs twice per round: with its own velocity split (synchronised, Vyas et al.: one
# square root and one division more per touching pair) and with LIGGGHTS's (--unsynchronised),
# which is the contact model LIGGGHTS computes.
# Usage: bench/compare_liggghts.sh [N=10000] [STEPS=1000] [WARMUP=200] [REPEAT=3]
# Env: BUILD (default build/cpu), OUT (default bench/out/N), LIGGGHTS (default liggghts).
set -euo pipefail
N=${1:-10000}
STEPS=${2:-1000}
WARMUP=${3:-200}
REPEAT=${4:-3}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD:-$ROOT/build/cpu}
BENCH=$BUILD/bench/segforce_bench
LIGGGHTS=${LIGGGHTS:-liggghts}
OUT=${OUT:-$ROOT/bench/out/$N}
mkdir -p "$OUT"
export OMP_PROC_BIND=false
[ -x "$BENCH" ] || { echo "no $BENCH: cmake --build $BUILD --target segforce_bench" >&2; exit 1; }
command -v "$LIGGGHTS" >/dev/null || { echo "no $LIGGGHTS: apt-get install -y liggghts" >&2; exit 1; }

echo "== machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores; commit $(git -C "$ROOT" rev-parse --short HEAD)"
echo "== load: $(uptime)"
DATA=$OUT/packing.data
if [ ! -s "$DATA" ]; then
  echo "== settling N=$N"
  OMP_NUM_THREADS=${SETTLE_THREADS:-2} "$BENCH" --n "$N" --steps 1 --warmup 0 --no-phases \
    --write-data "$DATA" --json "$OUT/settle.json" | tee "$OUT/settle.log"
fi

for r in $(seq 1 "$REPEAT"); do
  for t in 1 2; do
    echo "== segforce, $t thread(s), run $r  (load $(cut -d' ' -f1-3 /proc/loadavg))"
    for split in "" u; do  # "": segforce's own split; u: --unsynchronised (LIGGGHTS's)
      tag=segforce_${split:+u_}t${t}_r$r
      [ -n "$split" ] && echo "== segforce --unsynchronised, $t thread(s), run $r"
      OMP_NUM_THREADS=$t "$BENCH" --read-data "$DATA" --steps "$STEPS" --warmup "$WARMUP" \
        ${split:+--unsynchronised} --json "$OUT/$tag.json" > "$OUT/$tag.log"
      grep -E "contacts/particle|particle-steps/s|B/particle" "$OUT/$tag.log"
    done
  done
  echo "== LIGGGHTS, 1 core, run $r  (load $(cut -d' ' -f1-3 /proc/loadavg))"
  (cd "$OUT" && "$LIGGGHTS" -in "$ROOT/bench/liggghts/in.packing" -var data "$DATA" -var warmup "$WARMUP" \
     -var steps "$STEPS" -log "$OUT/liggghts_r$r.log" -screen none -nocite)
  grep "^Loop time" "$OUT/liggghts_r$r.log" | tail -1
  if command -v mpirun >/dev/null; then  # the same number of cores as segforce's 2 threads
    echo "== LIGGGHTS, 2 MPI ranks, run $r  (load $(cut -d' ' -f1-3 /proc/loadavg))"
    (cd "$OUT" && mpirun --allow-run-as-root --oversubscribe -np 2 "$LIGGGHTS" -in "$ROOT/bench/liggghts/in.packing" \
       -var data "$DATA" -var warmup "$WARMUP" -var steps "$STEPS" -log "$OUT/liggghts2_r$r.log" -screen none -nocite \
       >"$OUT/liggghts2_r$r.out" 2>&1) || echo "   (mpirun failed: $OUT/liggghts2_r$r.out)"
    grep "^Loop time" "$OUT/liggghts2_r$r.log" 2>/dev/null | tail -1 || true
  fi
done

python3 - "$OUT" "$REPEAT" "$STEPS" <<'PY'
import json, re, sys, glob
out, repeat, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
best, best_u = {}, {}
for t in (1, 2):
    recs = [json.load(open(f)) for f in glob.glob(f"{out}/segforce_t{t}_r*.json")]
    best[t] = max(recs, key=lambda j: j["particle_steps_per_s"])
    recs = [json.load(open(f)) for f in glob.glob(f"{out}/segforce_u_t{t}_r*.json")]
    best_u[t] = max(recs, key=lambda j: j["particle_steps_per_s"]) if recs else None
def rates(pattern):
    r = []
    for f in glob.glob(f"{out}/{pattern}"):
        loops = re.findall(r"Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms", open(f).read())
        if loops:
            t, p, n, a = loops[-1]
            r.append(int(a) * int(n) / float(t))
    return r
lig = rates("liggghts_r*.log")
lig2 = rates("liggghts2_r*.log")
mem = None
for f in glob.glob(f"{out}/liggghts_r*.log"):
    m = re.findall(r"Memory usage per processor = (\S+) Mbytes", open(f).read())
    if m: mem = float(m[-1]) * 1e6 / best[1]["n_total"]
L = max(lig)
b1 = best[1]
print(f"\nN = {b1['n_total']} spheres ({b1['n_mobile_per_system']} mobile + {b1['n_floor_per_system']} floor), "
      f"{b1['contacts_per_particle']:.2f} contacts/particle, phi {b1['phi_bulk']:.3f}, {steps} steps, best of {repeat}")
print(f"{'code':<10} {'threads':>7} {'particle-steps/s':>17} {'B/particle':>11} {'vs LIGGGHTS':>12}")
L2 = max(lig2) if lig2 else None
print("(vs LIGGGHTS: against LIGGGHTS on as many cores: 1 process, or 2 MPI ranks where mpirun ran)")
for name, bs in (("segforce", best), ("unsync", best_u)):
    for t in (1, 2):
        j = bs[t]
        if j is None:
            continue
        ref = L if t == 1 else L2
        ratio = j['particle_steps_per_s'] / ref if ref else float('nan')
        print(f"{name:<10} {t:>7} {j['particle_steps_per_s']:>17.4g} {j['bytes_per_particle']:>11.0f} "
              f"{ratio:>12.2f}")
print("(unsync: segforce --unsynchronised, the velocity split LIGGGHTS computes)")
print(f"{'LIGGGHTS':<10} {1:>7} {L:>17.4g} {mem if mem else float('nan'):>11.0f} {1.0:>12.2f}")
if L2:
    print(f"{'LIGGGHTS':<10} {2:>7} {L2:>17.4g} {'':>11} {1.0:>12.2f}")
json.dump({"segforce": {str(t): best[t] for t in best},
           "segforce_unsynchronised": {str(t): best_u[t] for t in best_u}, "liggghts_particle_steps_per_s": L,
           "liggghts_all": lig, "liggghts_2_ranks_particle_steps_per_s": L2, "liggghts_2_ranks_all": lig2,
           "liggghts_bytes_per_particle_total_process": mem},
          open(f"{out}/summary.json", "w"), indent=2)
PY
