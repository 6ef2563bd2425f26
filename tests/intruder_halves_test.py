#!/usr/bin/env python3
"""Test of scripts/intruder_halves.py on hand-made member files (no segforce run).

Reference (by hand): the force is k_sp (z_eq - z0) + m_i g, so a member whose mean height moves by
dz from the first half of its series to the second changes its force by k_sp dz, and by k_sp dz /
(phi rho g V_i) in the scaled force. Each series here is a ramp of 100 samples rising by H in all,
so its halves' means differ by 50 steps of H / 99: dz = H 50/99. Three members at R = 2 with
k_sp = 50 N/m, force 0.5 N and F/(phi rho g V_i) = 2 (so 1/(phi rho g V_i) = 4 per N) and H =
1.98, 3.96 and 5.94 mm (dz = 1, 2 and 3 mm) change it by 0.2, 0.4 and 0.6: mean 0.4 +- 0.2/sqrt(3).
Two members at R = 4 with flat series change it by 0, with the mean 1.5 of their F/(phi rho g V_i)
1 and 2 (+- 0.5). The paper's f(R) = (1 - 1.43 e^(-R/0.92)) (1 + 3.55 e^(-R/2.94)) is 2.343 at
R = 2 and 1.875 at R = 4, so R = 4 lies (1.5 - 1.875)/0.5 = -0.75 errors off it. A member
without results (failed) and an untethered one are skipped.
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


def member(name, R, fb, rise, tethered=True, results=True):
    with h5py.File(os.path.join(work, name + '.h5'), 'w') as f:
        c = f.create_group('case')
        c.attrs['intruder.size_ratio'] = np.bytes_(f'{R} d')
        c.attrs['intruder.tethered'] = np.bytes_('true' if tethered else 'false')
        c.attrs['spring_constant'] = 50.0
        z = 0.07 + np.linspace(0.0, rise, 100)
        f['intruder/z'] = z
        if results:
            r = f.create_group('results')
            r.attrs['force'] = 0.5 * fb / 2
            r.attrs['f_over_buoyancy'] = fb


member('a1', 2, 2.0, 0.00198)
member('a2', 2, 2.0, 0.00396)
member('a3', 2, 2.0, 0.00594)
member('b1', 4, 1.0, 0.0)
member('b2', 4, 2.0, 0.0)
member('failed', 2, 2.0, 0.5, results=False)
member('free', 2, 2.0, 0.5, tethered=False)
out = subprocess.run([sys.executable, script, work], check=True, capture_output=True, text=True).stdout
print(out)
rows = {}
for line in out.splitlines():
    m = re.match(r'\s*([0-9.]+)\s+(\d+)\s+([-+0-9.]+) \+-\s+([0-9.]+)\s+([0-9.]+)\s+([-+0-9.na]+)\s+([-+0-9.]+) \+-\s+'
                 r'([0-9.na]+)', line)
    if m:
        rows[float(m.group(1))] = [float(x) for x in m.groups()[1:]]  # nan parses too
assert set(rows) == {2.0, 4.0}, rows
n, fb, fb_e, paper, off, d, d_e = rows[2.0]
assert n == 3 and abs(fb - 2) < 1e-3 and abs(paper - 2.343) < 1e-3, rows[2.0]
assert math.isnan(off), rows[2.0]  # three equal forces: no error to scale by
assert abs(d - 0.4) < 1e-3 and abs(d_e - 0.2 / math.sqrt(3)) < 1e-3, rows[2.0]
n, fb, fb_e, paper, off, d, d_e = rows[4.0]
assert n == 2 and abs(fb - 1.5) < 1e-3 and abs(fb_e - 0.5) < 1e-3 and abs(paper - 1.875) < 1e-3, rows[4.0]
assert abs(off + 0.75) < 0.051 and abs(d) < 1e-3, rows[4.0]
assert '2 files skipped' in out, out
print('intruder_halves: ok')
