#!/usr/bin/env python3
"""GPU hours of the production Fig. 3a campaign (cases/paper/fig3a.toml), estimated from measured
batch throughputs (bench/RESULTS.md, "The whole Fig. 3a campaign at production length").

  segforce campaign cases/paper/fig3a.toml --dry-run --batch 512 --batch-particles 40000000 \
      --batch-speed-ratio 1.5 > prod.txt    # lids apart; without the option (default 4): lids together
  segforce campaign bench/campaign_fig3a.toml --dry-run --batch 512 --batch-particles 40000000 \
      --batch-speed-ratio 1.5 > bench.txt   # always with 1.5: its 148-member batch scales the spheres
  python3 bench/estimate_fig3a.py prod.txt bench.txt [RATES] [--split-dt] [--lids-together]
      [--anchor=A_SECONDS,B_RATE]

RATES names a set of measured rates below (default: h100-4b1ed66, whose ratios the others
rescale; h100-f68b37e-scaled is the newest). A prod.txt of lids together (one batch of 1.5-6 m/s)
needs --lids-together: without it the batch is costed at its fastest lid's small-engine rate.
--split-dt plans each batch's members of different time steps as batches of their own (the plan of segforce
before its per-system dt, 2026-12-22): both layouts from one dry run. --lids-together costs a batch
of several lid speeds (the default --batch-speed-ratio 4 since 2026-12-25) at its slowest lid's
rates, as if the faster lids' larger skins (numerics.skin_speed_exponent) kept them from setting
its rebuild pace at no cost: a model of that layout, not a measurement (their longer lists are
left out; bench/RESULTS.md, session 21).

Spheres per member: the bench's phase-B sphere count of its 148-member batch (1 972 236) per d^2 of
box area, times the member's box area (the boxes are the production ones); phase A likewise from
the bench's 590 177 bed spheres on its 35 beds. Phase A: 1 s loading + 2 s shear per bed, per
phase-A group (the beds of one time step) at that group's measured rate. Phase B: 0.5 s settle-in +
the measurement, which stops at u(F)/F < 3 % or 30 s; the stop times per R are those of the
estimate of 2026-12-18 (R <= 4: 30 s, 5: 22.5 s, 6: 12.6 s, 8: 5 s); member k needs
(0.5 + stop) / dt_k steps. The batch's engine is followed as its members end (a repack when the
running spheres fall below 0.9 of the engine's, as segforce does), each stretch at the rate
measured for a batch of about that many spheres (RATE_CURVE: log-log between the measured
batches, flat beyond them; a fast lid's batch scaled by its measured rate over the curve's;
MIXED_DT_FACTOR while the running members have more than one time step).
--anchor=A_SECONDS,B_RATE (a plan of one batch, the lids together) takes two numbers measured
on the production campaign itself, cut short (bench/RESULTS.md, session 23): its whole phase A's
wall time, and phase B's particle-steps per second over its first minutes, with every member
running. Phase A is then that time, and the phase B model's rates are scaled so that its first
stretch runs at B_RATE: only the tail, as the batch shrinks, is still modelled.
Before 2026-12-22 every member was costed at its whole batch's rate, which leaves out the slower
tail of a shrinking batch (1.34 h instead of 1.46 h for the layout of --split-dt).
"""
import math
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
    # H100, commit 4b1ed66 (per-system dt), bench/results/h100-4b1ed66/all-a.log (ec710fc: the same
    # code but for the per-system dt, six batches) for phase B; phase A from all-b.log's groups.
    'h100-4b1ed66': {
        (1.5, 1.776e-05): (5.28e8, 1.10e9),
        (3.0, 1.776e-05): (3.14e8, 3.86e8),
        (6.0, 1.776e-05): (3.08e8, 3.55e8),
        (1.5, 1.256e-05): (3.52e8, 6.33e8),
        (1.5, 2.512e-05): (2.77e8, 5.68e8),
        (1.5, 1.123e-05): (3.74e8, 4.41e8),
    },
}
# The same 204-member bench as h100-4b1ed66's all-b.log (the lids apart), run on other H100
# machines; no six-batch run was made there, so each of these sets is h100-4b1ed66's scaled, rate
# by rate, by the ratio of all-b.log's time to the run's for the same part of the bench: phase A by
# its group of that dt and the fast lids' by theirs; phase B of the 188-member batch by its time,
# the small engines' by the fast lids' mean. Single machines, so cross-machine ratios.
# Each entry: (phase A time per dt group, {fast lid: (phase A, phase B time)}, big phase B time), s.
_ALL_B = ({1.256e-05: 6.1, 1.776e-05: 25.2, 2.512e-05: 3.9, 1.123e-05: 6.5},  # 4b1ed66's all-b.log
          {3.0: (4.9, 3.2), 6.0: (5.0, 3.5)}, 32.2)
_SCALED = {
    # f09c742 (the code of ea8b30a), 2026-12-25 (session 21): bench/results/h100-b57ed1e,
    # campaign_fig3a_all-a-1.log
    'h100-f09c742-scaled': ({1.256e-05: 4.9, 1.776e-05: 20.3, 2.512e-05: 3.2, 1.123e-05: 5.3},
                            {3.0: (4.0, 2.8), 6.0: (4.0, 3.1)}, 24.5),
    # f68b37e (the head's code but for a refactor), 2026-12-25 (session 22): bench/results/
    # h100-f68b37e/layouts, apart-1.log and apart-2.log (--batch-speed-ratio 1.5), their means;
    # a slower machine than f09c742's (the same bench 82.1 and 79.7 s against 72.6 s)
    'h100-f68b37e-scaled': ({1.256e-05: 5.45, 1.776e-05: 23.7, 2.512e-05: 3.8, 1.123e-05: 5.95},
                            {3.0: (4.55, 2.9), 6.0: (4.6, 3.3)}, 25.95),
}


def _scaled(times, base_rates, base_curve):
    """base_rates and base_curve (h100-4b1ed66's) scaled by _ALL_B's times over `times`."""
    (a_0, lid_0, big_0), (a_t, lid_t, big_t) = _ALL_B, times
    big = big_0 / big_t
    small = 0.5 * sum(lid_0[v][1] / lid_t[v][1] for v in lid_t)  # the small engines' phase B
    rates = {}
    for (lid, dt), (a, b) in base_rates.items():
        if lid in lid_t:
            rates[lid, dt] = (a * lid_0[lid][0] / lid_t[lid][0], b * lid_0[lid][1] / lid_t[lid][1])
        else:
            rates[lid, dt] = (a * a_0[dt] / a_t[dt], b * (big if dt == 1.776e-05 else small))
    return rates, [(n, r * (big if n > 1e6 else small)) for n, r in base_curve]


RATES = RATE_SETS['h100-4b1ed66']
# Phase B rate (particle-steps/s) of a batch holding n spheres at lid 1.5 m/s, from the same calls:
# the measured batches' (spheres, rate); the two 2.2e5 batches (rho = 1250, 5000) averaged.
RATE_CURVES = {
    'h200-697ef5e': [(1.1e5, 3.47e8), (2.2e5, 4.94e8), (1.97e6, 1.14e9)],
    'h100-ecc11d6': [(1.1e5, 4.36e8), (2.2e5, 5.93e8), (1.97e6, 1.11e9)],
    'h100-4b1ed66': [(1.1e5, 4.41e8), (2.2e5, 6.0e8), (1.97e6, 1.10e9)],
}
for _name, _times in _SCALED.items():
    RATE_SETS[_name], RATE_CURVES[_name] = _scaled(_times, RATE_SETS['h100-4b1ed66'], RATE_CURVES['h100-4b1ed66'])
RATE_CURVE = RATE_CURVES['h100-4b1ed66']
# A batch whose running members have more than one time step runs slower per sphere than the
# curve: its members of the largest dt set the rebuild pace of all (rho = 5000 rebuilt every 20
# steps, rho = 2500 alone every 26). The factor is fitted to the one such batch measured, the
# 188-member batch of bench/results/h100-4b1ed66/all-b.log (phase B 32.2 s), by this model.
MIXED_DT_FACTOR = {'h200-697ef5e': 1.0, 'h100-ecc11d6': 1.0, 'h100-4b1ed66': 0.886}
for _name in _SCALED:  # the big batch's curve point is scaled by its own ratio: the factor stays
    MIXED_DT_FACTOR[_name] = MIXED_DT_FACTOR['h100-4b1ed66']
MIXED = MIXED_DT_FACTOR['h100-4b1ed66']
STOP = {0.5: 30, 0.75: 30, 1: 30, 1.25: 30, 1.5: 30, 2: 30, 2.5: 30, 3: 30, 4: 30, 5: 22.5, 6: 12.6, 8: 5}
REPACK_BELOW = 0.9


def parse(path):
    batches, cur = [], None
    for line in open(path):
        m = re.match(r'batch \d+: \d+ members on (\d+) beds, ~\d+ spheres, dt = ([0-9.e+-]+)(?: to [0-9.e+-]+)? s, '
                     r'lid ([0-9.]+)-([0-9.]+)', line)
        if m:
            cur = dict(members=[], beds=int(m.group(1)), dt=float(m.group(2)), lid=float(m.group(4)),
                       slowest_lid=float(m.group(3)), groups={})
            batches.append(cur)
            continue
        m = re.match(r'\s+phase A group \d+: (\d+) beds, dt = ([0-9.e+-]+) s', line)
        if m and cur is not None:
            cur['groups'][float(m.group(2))] = int(m.group(1))
            continue
        m = re.match(r'\s+m\d+\S*\s+tethered R = ([0-9.]+),.*?(?:dt = ([0-9.e+-]+) s\s+)?(\d+) x (\d+) x \d+ d\s*$', line)
        if m and cur is not None:
            dt = float(m.group(2)) if m.group(2) else cur['dt']
            cur['members'].append(dict(R=float(m.group(1)), dt=dt, area=int(m.group(3)) * int(m.group(4))))
    return batches


def group_beds(b, dt):
    # the beds of the batch's phase-A group of time step dt (the dry run's "phase A group" lines;
    # a batch of one time step has none: all its beds)
    return b['groups'][dt] if b['groups'] else b['beds']


def split_dt(batches):
    out = []
    for b in batches:
        for dt in sorted({m['dt'] for m in b['members']}):
            ms = [m for m in b['members'] if m['dt'] == dt]
            out.append(dict(b, members=ms, dt=dt, beds=group_beds(b, dt), groups={}))
    return out


def bed_area(members, beds):
    # the beds of a batch or group: its distinct boxes, scaled to their count
    areas = {m['area'] for m in members}
    return sum(areas) * beds / len(areas)


def rate_at(n):
    pts = RATE_CURVE
    if n <= pts[0][0]:
        return pts[0][1]
    for (n0, r0), (n1, r1) in zip(pts, pts[1:]):
        if n <= n1:
            f = math.log(n / n0) / math.log(n1 / n0)
            return math.exp(math.log(r0) + f * math.log(r1 / r0))
    return pts[-1][1]


def tail_seconds(members, dens_b, lid_scale):
    """Phase B wall time of one batch, followed as its members end (repacks as segforce does)."""
    ends = sorted(((0.5 + STOP[m['R']]) / m['dt'], dens_b * m['area'], m['dt']) for m in members)
    held = running = sum(n for _, n, _ in ends)
    t, step = 0.0, 0.0
    for k, (end, n, _) in enumerate(ends):
        mixed = len({dt for _, _, dt in ends[k:]}) > 1  # the members still running
        t += (end - step) * held / (rate_at(held) * lid_scale * (MIXED if mixed else 1.0))
        step = end
        running -= n
        if running < REPACK_BELOW * held:
            held = running
    return t


def key_rate(lid, dt, phase):
    key = min(RATES, key=lambda k: abs(k[0] - lid) / k[0] + abs(k[1] - dt) / k[1])
    return RATES[key][phase]


def main(prod_path, bench_path, split, lids_together=False, anchor=None):
    big = [b for b in parse(bench_path) if b['slowest_lid'] == b['lid'] == 1.5]
    if len(big) != 1 or len(big[0]['members']) != 148:
        sys.exit(f"{bench_path}: no single 148-member batch at lid 1.5 m/s: make it with --batch-speed-ratio 1.5")
    big = big[0]
    dens_b = 1972236 / sum(m['area'] for m in big['members'])
    dens_a = 590177 / bed_area(big['members'], big['beds'])
    batches = parse(prod_path)
    if lids_together:
        for b in batches:
            b['lid'] = b['slowest_lid']
    if split:
        batches = split_dt(batches)
    if anchor and len(batches) != 1:
        sys.exit(f"--anchor: {prod_path} plans {len(batches)} batches; it needs one (the lids together)")
    total_ps = total_h = 0.0
    for b in batches:
        ps_a = h_a = 0.0
        for dt in sorted({m['dt'] for m in b['members']}):  # the phase-A groups
            ms = [m for m in b['members'] if m['dt'] == dt]
            ps = dens_a * bed_area(ms, group_beds(b, dt)) * 3.0 / dt
            ps_a += ps
            h_a += ps / key_rate(b['lid'], dt, 0) / 3600
        ps_b = sum(dens_b * m['area'] * (0.5 + STOP[m['R']]) / m['dt'] for m in b['members'])
        # a fast lid's batch: the curve scaled by its key's rate over the curve's at that size
        n0 = dens_b * sum(m['area'] for m in b['members'])
        scale = key_rate(b['lid'], b['dt'], 1) / rate_at(n0) if b['lid'] > 1.5 * 1.01 else 1.0
        if anchor:  # measured: phase A's time; phase B's first stretch at the rate measured
            h_a = anchor[0] / 3600
            mixed = len({m['dt'] for m in b['members']}) > 1
            scale = anchor[1] / (rate_at(n0) * (MIXED if mixed else 1.0))
        h_b = tail_seconds(b['members'], dens_b, scale) / 3600
        total_ps += ps_a + ps_b
        total_h += h_a + h_b
        dts = sorted({m['dt'] for m in b['members']})
        print(f"{len(b['members']):3d} members, lid {b['lid']} m/s, dt {', '.join(f'{d:.4g}' for d in dts)} s: "
              f"phase A {ps_a:.2e}, B {ps_b:.2e} particle-steps, {h_a + h_b:.2f} GPU h (A {h_a:.2f}, B {h_b:.2f})")
    print(f"all: {total_ps:.2e} particle-steps, {total_h:.2f} GPU h")


if __name__ == '__main__':
    flags = [a for a in sys.argv[1:] if a.startswith('--')]
    args = [a for a in sys.argv[1:] if not a.startswith('--')]
    anchor = None
    for f in flags:
        if f.startswith('--anchor='):
            try:
                anchor = tuple(float(x) for x in f[len('--anchor='):].split(','))
            except ValueError:
                anchor = ()
            if len(anchor) != 2 or min(anchor) <= 0:
                sys.exit(f"{f}: expected --anchor=A_SECONDS,B_RATE, two positive numbers, e.g. --anchor=213.5,1.44e9")
    if len(args) not in (2, 3) or (len(args) == 3 and args[2] not in RATE_SETS) or \
            any(f not in ('--split-dt', '--lids-together') and not f.startswith('--anchor=') for f in flags):
        sys.exit(__doc__ + '\nrate sets: ' + ', '.join(RATE_SETS))
    if len(args) == 3:
        RATES = RATE_SETS[args[2]]
        RATE_CURVE = RATE_CURVES[args[2]]
        MIXED = MIXED_DT_FACTOR[args[2]]
    main(args[0], args[1], '--split-dt' in flags, '--lids-together' in flags, anchor)
