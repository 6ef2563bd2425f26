#!/usr/bin/python3
"""Markdown rows for bench/RESULTS.md from segforce_bench JSON records.

    bench/tabulate.py bench/results/DIR/*.json

One row per record: device, commit, systems x particles, particle-steps/s, ms/step, memory per
particle, and the phase split of the fenced second pass (ms/step).
"""
import json
import sys

PHASES = ["neighbour build", "contact forces", "integration", "diagnostics", "other kernels"]


def main(paths):
    print("| device | commit | case | N (all systems) | particle-steps/s | ms/step | B/particle | "
          + " | ".join(PHASES) + " |")
    print("| --- " * (7 + len(PHASES)) + "|")
    rows = []
    for p in paths:
        with open(p) as f:
            d = json.load(f)
        if "particle_steps_per_s" not in d:
            continue
        ph = d.get("phase_s_per_step", {})
        case = f"packing {d['systems']} x {d['n_mobile_per_system']:.0e}".replace("e+0", "e")
        rows.append((d["n_total"], d["systems"], "| {} | {} | {} | {:,} | {:.3g} | {:.4g} | {:.0f} | {} |".format(
            d["device"], d["commit"], case, d["n_total"], d["particle_steps_per_s"], 1e3 * d["s_per_step"],
            d["bytes_per_particle"], " | ".join("{:.4f}".format(1e3 * ph[k]) if k in ph else "-" for k in PHASES))))
    for _, _, r in sorted(rows):
        print(r)


if __name__ == "__main__":
    main(sys.argv[1:])
