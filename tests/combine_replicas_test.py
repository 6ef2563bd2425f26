#!/usr/bin/env python3
"""Test of scripts/combine_replicas.py on a hand-made results table (no segforce run).

Reference (inverse-variance mean, by hand): three replicas of one condition with F/(m_i g) =
1, 2, 3 and errors 1, 1, 1 combine to 2 +- 1/sqrt(3) with chi2/dof = ((1-2)^2 + (3-2)^2)/2 = 1;
two replicas of another R with 4 +- 1 and 6 +- 2 to (4/1 + 6/4)/(1 + 1/4) = 4.4 +- sqrt(0.8);
a failed member (status 1) and an untethered one are left out.
    python3 combine_replicas_test.py SCRIPT WORKDIR
"""
import json
import math
import os
import subprocess
import sys

import h5py
import numpy as np

script, work = sys.argv[1], sys.argv[2]
os.makedirs(work, exist_ok=True)
cols = ["status", "tethered", "R", "R_rho", "rho", "P0", "gammadot", "g", "mu_i", "seed", "f_over_mg",
        "f_over_mg_err", "f_over_buoyancy", "f_over_buoyancy_err", "phi", "measured_time", "particles", "wall_time"]
rows = []
def row(status, tethered, R, seed, f, e):
    rows.append([status, tethered, R, 1, 2500, 600, 10, 9.81, 0.5, seed, f, e, f / 0.5, e / 0.5, 0.5, 3.0, 9701, 60])
row(0, 1, 1, 1, 1.0, 1.0)
row(0, 1, 1, 2, 2.0, 1.0)
row(0, 1, 1, 3, 3.0, 1.0)
row(1, 1, 1, 4, 50.0, 1.0)   # failed: left out
row(0, 0, 1, 5, 70.0, 1.0)   # untethered: left out
row(0, 1, 2, 1, 4.0, 1.0)
row(0, 1, 2, 2, 6.0, 2.0)
table = os.path.join(work, "table.h5")
with h5py.File(table, "w") as f:
    g = f.create_group("campaign")
    g["table"] = np.array(rows, dtype=float)
    g.attrs["columns"] = np.bytes_(",".join(cols))
out = os.path.join(work, "combined.json")
subprocess.run([sys.executable, script, table, "--json", out], check=True)
got = json.load(open(out))
ok = True
def near(what, a, b):
    global ok
    if not math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12):
        print(f"FAIL {what}: {a} != {b}")
        ok = False
if len(got) != 2:
    sys.exit(f"FAIL: {len(got)} conditions, expected 2")
r1, r2 = got
near("R=1 replicas", r1["replicas"], 3)
near("R=1 mean", r1["f_over_mg"], 2.0)
near("R=1 error", r1["f_over_mg_err"], 1 / math.sqrt(3))
near("R=1 chi2/dof", r1["f_over_mg_chi2_dof"], 1.0)
near("R=1 buoyancy mean", r1["f_over_buoyancy"], 4.0)
near("R=1 time", r1["measured_time_s"], 9.0)
near("R=2 replicas", r2["replicas"], 2)
near("R=2 mean", r2["f_over_mg"], 4.4)
near("R=2 error", r2["f_over_mg_err"], math.sqrt(0.8))
print("combine_replicas: ok" if ok else "combine_replicas: FAILED")
sys.exit(0 if ok else 1)
