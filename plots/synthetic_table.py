#!/usr/bin/env python3
"""A synthetic campaign results table, for checking the figure script without running a campaign.

    python3 plots/synthetic_table.py OUT.h5 [--seed N]

Writes the layout of `segforce campaign` (/campaign/table with @columns, the string datasets) with
members like the paper's campaigns: the tethered R x R_rho grid at the reference flow, varying rho
and rho_i, P0, gammadot and g, the extreme cases (I = 0.005, mu_i = 0), the contact-ratio sweep and
the untethered grid. Values follow the paper's model F = f(R) phi rho g V_i with Gaussian noise of
a few per cent; the untethered outcomes follow the neutral curve, "neutral" near it. NOT results:
the file says so in /campaign@description.
"""
import argparse

import h5py
import numpy as np

COLUMNS = ("index group status tethered R R_rho rho rho_i P0 gammadot g mu_i mu seed d box_length box_width height "
           "particles dt spring_constant z0 z_eq z_eq_err z_eq_err_blocking force force_err intruder_mass f_over_mg "
           "f_over_mg_err f_over_buoyancy f_over_buoyancy_err phi phi_err contact_ratio contact_ratio_err "
           "measured_time target_reached mean_displacement classification I wall_time batch batch_members "
           "batch_particles").split()
P = dict(c1=1.43, c2=3.55, R1=0.92, R2=2.94)


def f_of_R(R):
    return (1 - P["c1"] * np.exp(-R / P["R1"])) * (1 + P["c2"] * np.exp(-R / P["R2"]))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("output")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    Rs = [0.5, 0.75, 1, 1.25, 1.5, 2, 2.5, 3, 4, 5, 6, 8]
    members = []  # (group, label, tethered, R, R_rho, rho, P0, gammadot, g, mu_i)
    for Rr in (0.5, 1, 1.5, 2, 3):
        members += [(0, "R_rho sweep", 1, R, Rr, 2500, 600, 10, 9.81, 0.5) for R in Rs]
    for rho, rho_i in ((5000, 2500), (1250, 1250), (1250, 2500), (1000, 3000)):
        members += [(1, f"rho = {rho}, rho_i = {rho_i}", 1, R, rho_i / rho, rho, 600, 10, 9.81, 0.5) for R in Rs[::2]]
    for P0, G, g in ((1200, 10, 9.81), (3000, 10, 9.81), (600, 20, 9.81), (600, 40, 9.81), (600, 10, 5), (600, 10, 15)):
        members += [(2, "flow", 1, R, 1, 2500, P0, G, g, 0.5) for R in [0.5, 1, 1.5, 2, 3, 4, 6, 8]]
    members += [(3, "I = 0.005", 1, R, 1, 2500, 3000, 1, 9.81, 0.5) for R in [0.5, 1, 2, 4, 8]]
    members += [(3, "mu_i = 0", 1, R, 1, 2500, 1800, 20, 9.81, 0.0) for R in [0.5, 1, 2, 4, 8]]
    members += [(4, "contacts", 1, R, 1, 2500, 2200, 20, 9.81, 0.5) for R in [0.5, 0.75, 1, 1.5, 2, 3, 4, 6, 8]]
    for R in (0.5, 0.75, 1, 1.5, 2, 3, 4, 6):
        members += [(5, "untethered grid", 0, R, Rr, 2500, 600, 20, 9.81, 0.5)
                    for Rr in (0.5, 0.75, 1, 1.25, 1.5, 1.75, 2, 2.25, 2.5, 2.75, 3)]
    d = 0.005
    rows, names, labels = [], [], []
    for i, (grp, label, teth, R, Rr, rho, P0, G, g, mu_i) in enumerate(members):
        row = dict.fromkeys(COLUMNS, np.nan)
        phi = 0.58 - 0.25 * (G * d * np.sqrt(rho / (P0 + 0.57 * rho * g * 0.075)))
        V = np.pi / 6 * (R * d) ** 3
        f = f_of_R(R) if mu_i > 0 else 1 + 0.1 * (f_of_R(R) - 1)
        if G == 1:
            f *= 1.25  # near yielding the force is higher (the paper's inset)
        rel = 0.04 + 0.04 * rng.random()
        fb = f * (1 + rel * rng.standard_normal())
        F = fb * phi * rho * g * V
        m = Rr * rho * V
        I = G * d * np.sqrt(rho / (P0 + phi * rho * g * 0.075))
        row.update(index=i, group=grp, status=0, tethered=teth, R=R, R_rho=Rr, rho=rho, rho_i=Rr * rho, P0=P0,
                   gammadot=G, g=g, mu_i=mu_i, mu=0.5, seed=1, d=d, box_length=max(30, np.ceil(3 * R)),
                   box_width=max(10, np.ceil(3 * R)), height=30, phi=phi, phi_err=0.002, I=I, intruder_mass=m)
        if teth:
            row.update(force=F, force_err=rel * F, f_over_mg=F / (m * g), f_over_mg_err=rel * F / (m * g),
                       f_over_buoyancy=fb, f_over_buoyancy_err=rel * fb, measured_time=30,
                       contact_ratio=0.9 - 0.6 * np.exp(-(R - 0.3) / 1.5) + 0.02 * rng.standard_normal(),
                       contact_ratio_err=0.02)
        else:
            margin = phi * f_of_R(R) - Rr + 0.08 * rng.standard_normal()
            row.update(classification=0 if abs(margin) < 0.1 else np.sign(margin), measured_time=500)
        rows.append([row[c] for c in COLUMNS])
        names.append(f"m{i:04d}-R{R:g}-Rrho{Rr:g}")
        labels.append(label)
    with h5py.File(args.output, "w") as h:
        gr = h.create_group("campaign")
        gr.create_dataset("table", data=np.array(rows, dtype=float))
        gr.attrs["columns"] = np.bytes_(",".join(COLUMNS))
        for k, v in (("name", names), ("label", labels), ("file", [""] * len(names)),
                     ("stop_reason", ["synthetic"] * len(names)), ("message", [""] * len(names))):
            gr.create_dataset(k, data=np.array([s.encode() for s in v], dtype="S"))
        gr.attrs["name"] = np.bytes_("synthetic")
        gr.attrs["description"] = np.bytes_("SYNTHETIC data from the paper's model plus noise: for checking plots only")
    print(f"wrote {args.output}: {len(rows)} synthetic members")


if __name__ == "__main__":
    main()
