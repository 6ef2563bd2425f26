#!/usr/bin/env python3
"""Combine replicas of a campaign's results table (docs/campaigns.md, "The results table").

Members that differ only in their seed are replicas of one condition. For each condition this
prints the inverse-variance mean of F/(m_i g) and F/(phi rho g V_i) with its standard error,
chi2/dof of the replicas about it (about 1 when the members' own errors are right), the number
of replicas, their total measured intruder time and spheres, and the paper's f(R) beside it.

    python3 scripts/combine_replicas.py out/checks/r_report_gpu.h5 [more tables] [--json OUT.json]

Reads the table with h5py only (no segforce needed).
"""
import argparse
import json
import math
import sys

import h5py
import numpy as np

# The paper's fit of f(R) (Jing et al. 2020): F = f(R) phi rho g V_i.
PAPER = dict(c1=1.43, c2=3.55, R1=0.92, R2=2.94)
CONDITION = ("tethered", "R", "R_rho", "rho", "P0", "gammadot", "g", "mu_i")


def paper_f(R):
    p = PAPER
    return (1 - p["c1"] * math.exp(-R / p["R1"])) * (1 + p["c2"] * math.exp(-R / p["R2"]))


def read(path):
    with h5py.File(path, "r") as f:
        t = np.atleast_2d(f["/campaign/table"][()])
        cols = f["/campaign"].attrs["columns"]
        cols = (cols.decode() if isinstance(cols, bytes) else str(cols)).split(",")
    return {c: t[:, k] for k, c in enumerate(cols)}


def finite_int(v):
    return int(v) if np.isfinite(v) else -1


def weighted(values, errors):
    """Inverse-variance mean, its error, chi2/dof (nan for one value)."""
    w = 1.0 / errors**2
    mean = float(np.sum(w * values) / np.sum(w))
    err = float(1.0 / math.sqrt(np.sum(w)))
    dof = len(values) - 1
    chi2 = float(np.sum(w * (values - mean) ** 2))
    return mean, err, (chi2 / dof if dof > 0 else float("nan"))


def combine(tables):
    rows = {}
    for d in tables:
        ok = (d["status"] == 0) & (d["tethered"] == 1) & np.isfinite(d["f_over_mg_err"]) & (d["f_over_mg_err"] > 0)
        for i in np.nonzero(ok)[0]:
            key = tuple(float(d[c][i]) for c in CONDITION)
            rows.setdefault(key, []).append({c: float(d[c][i]) for c in d})
    out = []
    for key in sorted(rows, key=lambda k: (k[1], k[2:])):
        r = rows[key]
        fm = np.array([x["f_over_mg"] for x in r])
        fme = np.array([x["f_over_mg_err"] for x in r])
        fb = np.array([x["f_over_buoyancy"] for x in r])
        fbe = np.array([x["f_over_buoyancy_err"] for x in r])
        m_mg, e_mg, c_mg = weighted(fm, fme)
        m_b, e_b, c_b = weighted(fb, fbe)
        cond = dict(zip(CONDITION, key))
        out.append(
            dict(
                condition=cond,
                replicas=len(r),
                seeds=sorted(int(x["seed"]) for x in r),
                f_over_mg=m_mg,
                f_over_mg_err=e_mg,
                f_over_mg_chi2_dof=c_mg,
                f_over_buoyancy=m_b,
                f_over_buoyancy_err=e_b,
                f_over_buoyancy_chi2_dof=c_b,
                phi=float(np.mean([x["phi"] for x in r])),
                measured_time_s=float(np.sum([x["measured_time"] for x in r])),
                particles_each=finite_int(np.median([x["particles"] for x in r])),
                wall_time_s=float(np.max([x["wall_time"] for x in r])),
                paper_f=paper_f(cond["R"]),
            )
        )
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("tables", nargs="+")
    ap.add_argument("--json", help="write the combined rows as JSON here")
    a = ap.parse_args()
    try:
        rows = combine([read(p) for p in a.tables])
    except (OSError, KeyError) as e:
        sys.exit(f"combine_replicas: cannot read a results table: {e}")
    if not rows:
        sys.exit("combine_replicas: no finished tethered members with errors in " + ", ".join(a.tables))
    print(f"{'R':>5} {'R_rho':>5} {'P0':>6} {'gd':>5} {'n':>3} {'F/(m_i g)':>16} {'chi2/dof':>8} "
          f"{'F/(phi rho g V_i)':>18} {'paper f(R)':>10} {'phi':>6} {'t_meas':>7} {'spheres':>8}")
    for r in rows:
        c = r["condition"]
        print(f"{c['R']:5g} {c['R_rho']:5g} {c['P0']:6g} {c['gammadot']:5g} {r['replicas']:3d} "
              f"{r['f_over_mg']:8.3f} +- {r['f_over_mg_err']:5.3f} {r['f_over_mg_chi2_dof']:8.2f} "
              f"{r['f_over_buoyancy']:9.3f} +- {r['f_over_buoyancy_err']:5.3f} {r['paper_f']:10.3f} "
              f"{r['phi']:6.3f} {r['measured_time_s']:6.1f}s {r['particles_each']:8d}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
