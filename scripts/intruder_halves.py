#!/usr/bin/env python3
"""Does a tethered intruder still drift during its measurement? (docs/physics.md, "R_rho = 1 and 2
together").

For each size ratio R in a campaign's member files this prints the plain mean of F/(phi rho g V_i)
over the members with its standard error, the paper's f(R), and the change of the force from the
first half of each member's record to the second: F = k_sp (z_eq - z0) + m_i g, so the change is
k_sp times the change of the mean height (/intruder/z), scaled like the force. An intruder still
settling in drifts; one in steady state gives a change within its error.

    python3 scripts/intruder_halves.py out/checks/fit_gpu_rrho_members

Reads the member files with h5py only (no segforce needed).
"""
import argparse
import collections
import glob
import math
import os
import sys

import h5py
import numpy as np


def number(v):
    """A case attribute: a number, or text such as b'0.5 d' whose first word is one."""
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, str):
        v = v.split()[0]
    return float(v)


def paper_f(R, c1=1.43, c2=3.55, R1=0.92, R2=2.94):
    return (1 - c1 * math.exp(-R / R1)) * (1 + c2 * math.exp(-R / R2))


def mean_sem(v):
    v = np.asarray(v, dtype=float)
    if len(v) < 2:
        return float(v.mean()), float('nan')
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v)))


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('member_dir', help="a campaign's member folder (its *.h5 files)")
    a = ap.parse_args(argv)
    files = sorted(glob.glob(os.path.join(a.member_dir, '*.h5')))
    if not files:
        sys.exit(f'intruder_halves: no .h5 files in {a.member_dir}')
    force, change = collections.defaultdict(list), collections.defaultdict(list)
    skipped = 0
    for path in files:
        with h5py.File(path, 'r') as f:
            if 'intruder/z' not in f or 'results' not in f or 'force' not in f['results'].attrs:
                skipped += 1  # failed, untethered or not an intruder run
                continue
            case, res = f['case'].attrs, f['results'].attrs
            tethered = case.get('intruder.tethered', b'true')
            if (tethered.decode() if isinstance(tethered, bytes) else str(tethered)).lower() in ('false', '0'):
                skipped += 1
                continue
            R = number(case['intruder.size_ratio'])
            k = number(case['spring_constant'])
            z = f['intruder/z'][:]
            if len(z) < 4 or res['force'] == 0:
                skipped += 1
                continue
            per_force = res['f_over_buoyancy'] / res['force']  # 1 / (phi rho g V_i)
            half = len(z) // 2
            force[R].append(res['f_over_buoyancy'])
            change[R].append(k * (z[half:].mean() - z[:half].mean()) * per_force)
    print('    R   n  F/(phi rho g V_i)   paper f(R)  (mean - paper)/error   second half - first half')
    for R in sorted(force):
        m, e = mean_sem(force[R])
        d, de = mean_sem(change[R])
        off = (m - paper_f(R)) / e if e > 0 else float('nan')  # nan: one member, or all equal
        print(f'{R:5g} {len(force[R]):3d}  {m:7.3f} +- {e:6.3f}   {paper_f(R):6.3f}     {off:+6.1f}'
              f'               {d:+7.3f} +- {de:6.3f}')
    if skipped:
        print(f'({skipped} files skipped: failed, untethered or without an intruder series)')


if __name__ == '__main__':
    main(sys.argv[1:])
