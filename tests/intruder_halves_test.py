#!/usr/bin/env python3
"""Test of scripts/intruder_halves.py on hand-made member files (no segforce run).

Reference (by hand): the force is k_sp (z_eq - z0) + m_i g, so a member whose height series steps
by dz from its first half to its second changes its force by k_sp dz, and by k_sp dz / (phi rho g
V_i) in the scaled force. Three members at R = 2 with k_sp = 50 N/m, force 0.5 N and
F/(phi rho g V_i) = 2 (so 1/(phi rho g V_i) = 4 per N) and steps of 1, 2 and 3 mm change it by
0.2, 0.4 and 0.6: mean 0.4 +- 0.2/sqrt(3). Two members at R = 4 with flat series change it by 0,
with the mean 1.5 of their F/(phi rho g V_i) 1 and 2 (+- 0.5). A member without results (failed)
and an untethered one are skipped.
    python3 intruder_halves_test.py SCRIPT WORKDIR
"""
import math
import os
import re
import subprocess
import sys

import h5py
import numpy as np

script, work = sys.argv[1], sys.argv[2]
os.makedirs(work, exist_ok=True)
for f in os.listdir(work):
    os.remove(os.path.join(work, f))


def member(name, R, fb, dz, tethered=True, results=True):
    with h5py.File(os.path.join(work, name + '.h5'), 'w') as f:
        c = f.create_group('case')
        c.attrs['intruder.size_ratio'] = np.bytes_(f'{R} d')
        c.attrs['intruder.tethered'] = np.bytes_('true' if tethered else 'false')
        c.attrs['spring_constant'] = 50.0
        z = np.full(100, 0.07)
        z[50:] += dz
        f['intruder/z'] = z
        if results:
            r = f.create_group('results')
            r.attrs['force'] = 0.5 * fb / 2
            r.attrs['f_over_buoyancy'] = fb


member('a1', 2, 2.0, 0.001)
member('a2', 2, 2.0, 0.002)
member('a3', 2, 2.0, 0.003)
member('b1', 4, 1.0, 0.0)
member('b2', 4, 2.0, 0.0)
member('failed', 2, 2.0, 0.5, results=False)
member('free', 2, 2.0, 0.5, tethered=False)
out = subprocess.run([sys.executable, script, work], check=True, capture_output=True, text=True).stdout
print(out)
rows = {}
for line in out.splitlines():
    m = re.match(r'\s*([0-9.]+)\s+(\d+)\s+([-+0-9.]+) \+-\s+([0-9.]+)\s+[0-9.]+\s+[-+0-9.na]+\s+([-+0-9.]+) \+-\s+([0-9.na]+)',
                 line)
    if m:
        rows[float(m.group(1))] = [float(x) for x in m.groups()[1:]]
assert set(rows) == {2.0, 4.0}, rows
n, fb, fb_e, d, d_e = rows[2.0]
assert n == 3 and abs(fb - 2) < 1e-3 and abs(d - 0.4) < 1e-3 and abs(d_e - 0.2 / math.sqrt(3)) < 1e-3, rows[2.0]
n, fb, fb_e, d, d_e = rows[4.0]
assert n == 2 and abs(fb - 1.5) < 1e-3 and abs(fb_e - 0.5) < 1e-3 and abs(d) < 1e-3, rows[4.0]
assert '2 files skipped' in out, out
print('intruder_halves: ok')
