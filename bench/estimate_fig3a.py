#!/usr/bin/env python3
"""GPU hours of the production Fig. 3a campaign (cases/paper/fig3a.toml), estimated from measured
batch throughputs (bench/RESULTS.md, "The whole Fig. 3a campaign at production length").

  segforce campaign cases/paper/fig3a.toml --dry-run --batch 512 --batch-particles 40000000 > prod.txt
  segforce campaign bench/campaign_fig3a.toml --dry-run --batch 512 --batch-particles 40000000 > bench.txt
  python3 bench/estimate_fig3a.py prod.txt bench.txt [RATES]

RATES names a set of measured rates below (default: the newest, h100-ecc11d6).

Spheres per member: the bench's phase-B sphere count of its 148-member batch (1 972 236) per d^2 of
box area, times the member's box area (the boxes are the production ones); phase A likewise from
the bench's 590 177 bed spheres on its 35 beds. Phase A: 1 s loading + 2 s shear per bed. Phase B:
0.5 s settle-in + the measurement, which stops at u(F)/F < 3 % or 30 s; the stop times per R are
those of the estimate of 2026-12-18 (R <= 4: 30 s, 5: 22.5 s, 6: 12.6 s, 8: 5 s). Each member
costs until its own end (repacks), at the rate of its whole batch (a shrinking batch's tail runs
slower: an underestimate there). RATES holds the measured particle-steps per second (phase A, B).
"""
import re
import sys

# Keys: (lid speed m/s, dt s) of a production batch; values: (phase A, phase B) particle-steps/s.
RATE_SETS = {
    # H200, commit 697ef5e (sheared frame), bench/results/h200-697ef5e: campaign-frame.log and
    # campaign-fig2c-frame.log.
    'h200-697ef5e': {
        (1.5, 1.776e-05): (5.63e8, 1.14e9),   # the 148-member batch
        (3.0, 1.776e-05): (3.23e8, 2.98e8),
        (6.0, 1.776e-05): (3.16e8, 2.90e8),
        (1.5, 1.256e-05): (3.67e8, 5.29e8),   # fig2c, rho = 1250
        (1.5, 2.512e-05): (2.89e8, 4.58e8),   # rho = 5000
        (1.5, 1.123e-05): (3.91e8, 3.47e8),   # rho = 1000
    },
    # H100, commit ecc11d6 (intruder rows by teams), bench/results/h100-ecc11d6: fig3a-b.log and
    # fig2c-b.log.
    'h100-ecc11d6': {
        (1.5, 1.776e-05): (5.09e8, 1.11e9),
        (3.0, 1.776e-05): (3.26e8, 3.95e8),
        (6.0, 1.776e-05): (3.25e8, 3.65e8),
        (1.5, 1.256e-05): (3.50e8, 6.27e8),
        (1.5, 2.512e-05): (2.63e8, 5.59e8),
        (1.5, 1.123e-05): (3.61e8, 4.36e8),
    },
}
RATES = RATE_SETS['h100-ecc11d6']
STOP = {0.5: 30, 0.75: 30, 1: 30, 1.25: 30, 1.5: 30, 2: 30, 2.5: 30, 3: 30, 4: 30, 5: 22.5, 6: 12.6, 8: 5}


def parse(path):
    batches, cur = [], None
    for line in open(path):
        m = re.match(r'batch \d+: \d+ members on (\d+) beds, ~\d+ spheres, dt = ([0-9.e+-]+) s, lid [0-9.]+-([0-9.]+)', line)
        if m:
            cur = dict(members=[], beds=int(m.group(1)), dt=float(m.group(2)), lid=float(m.group(3)))
            batches.append(cur)
            continue
        m = re.match(r'\s+m\d+\S*\s+tethered R = ([0-9.]+),.*\s(\d+) x (\d+) x \d+ d\s*$', line)
        if m and cur is not None:
            cur['members'].append(dict(R=float(m.group(1)), area=int(m.group(2)) * int(m.group(3))))
    return batches


def bed_area(b):
    areas = {m['area'] for m in b['members']}
    return sum(areas) * b['beds'] / len(areas)  # the beds of a batch: its distinct boxes, scaled to their count


def main(prod_path, bench_path):
    big = parse(bench_path)[0]
    dens_b = 1972236 / sum(m['area'] for m in big['members'])
    dens_a = 590177 / bed_area(big)
    total_ps = total_h = 0.0
    for b in parse(prod_path):
        key = min(RATES, key=lambda k: abs(k[0] - b['lid']) / k[0] + abs(k[1] - b['dt']) / k[1])
        ra, rb = RATES[key]
        ps_a = dens_a * bed_area(b) * 3.0 / b['dt']
        ps_b = sum(dens_b * m['area'] * (0.5 + STOP[m['R']]) / b['dt'] for m in b['members'])
        h = (ps_a / ra + ps_b / rb) / 3600
        total_ps += ps_a + ps_b
        total_h += h
        print(f"{len(b['members']):3d} members, lid {b['lid']} m/s, dt {b['dt']:.4g} s: "
              f"phase A {ps_a:.2e}, B {ps_b:.2e} particle-steps, {h:.2f} GPU h")
    print(f"all: {total_ps:.2e} particle-steps, {total_h:.2f} GPU h")


if __name__ == '__main__':
    if len(sys.argv) not in (3, 4) or (len(sys.argv) == 4 and sys.argv[3] not in RATE_SETS):
        sys.exit(__doc__ + '\nrate sets: ' + ', '.join(RATE_SETS))
    if len(sys.argv) == 4:
        RATES = RATE_SETS[sys.argv[3]]
    main(sys.argv[1], sys.argv[2])
