#!/usr/bin/env python3
"""The paper's figures (Jing et al. 2020: Figs. 1b, 2a-d, 3a, 3b, 4a) from segforce campaign tables.

    python3 plots/paper_figures.py TABLE.h5 [TABLE.h5 ...] [--fit FIT.h5] [--rheology RHEO.h5]
                                   [--fig 2a 2b ... | all] [-o DIR]

TABLE.h5: results tables of `segforce campaign` (several are read as one: e.g. fig2ab and fig2c for
Fig. 2c); only finished members are drawn. FIT.h5: the file of `segforce fit` (its f(R) is drawn in
Figs. 3a and 4a; without it the paper's f(R) is drawn, labelled so). RHEO.h5: a `segforce rheology`
table for Fig. 1b (drawn by scripts/plot_rheology.py). Each figure goes to DIR/figNN.png and .pdf
(default DIR: the first table's folder plus /figures).

Error bars are +-1 standard error of the time mean (Zhang 2006) as stored in the table; the
"reference flow" of Figs. 2a, 2b is the most common (rho, P0, gammadot, g) of the tethered members.
Needs numpy, h5py and matplotlib.
"""
import argparse
import os
import subprocess
import sys

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

PAPER = {"c1": 1.43, "c2": 3.55, "R1": 0.92, "R2": 2.94, "phi": 0.55}
FIGURES = ["1b", "2a", "2b", "2c", "2d", "3a", "3b", "4a"]
MARKERS = "osD^v<>phX*"


def text(v):
    return v.decode() if isinstance(v, (bytes, np.bytes_)) else str(v)


def read_tables(paths):
    """Rows of all tables, as a dict of numpy arrays (numbers) and lists (strings)."""
    cols, rows = None, []
    strings = {"name": [], "label": []}
    for p in paths:
        with h5py.File(p, "r") as f:
            g = f["campaign"]
            c = text(g.attrs["columns"]).split(",")
            t = np.atleast_2d(g["table"][()])
            if cols is None:
                cols = c
            rows.append(np.column_stack([t[:, c.index(k)] if k in c else np.full(len(t), np.nan) for k in cols]))
            for k in strings:
                strings[k] += [text(s) for s in g[k][()]]
    table = np.vstack(rows) if rows else np.zeros((0, 0))
    d = {k: table[:, i] for i, k in enumerate(cols)}
    d.update(strings)
    keep = d["status"] == 0
    return {k: (v[keep] if isinstance(v, np.ndarray) else [s for s, ok in zip(v, keep) if ok]) for k, v in d.items()}


def read_fit(path):
    if not path:
        return dict(PAPER, source="paper (Jing et al. 2020)", ok=True)
    with h5py.File(path, "r") as f:
        a = f["fit/f_of_R"].attrs
        out = {k: float(a[k]) for k in ("c1", "c2", "R1", "R2", "phi")}
        for k in ("c1", "c2", "R1", "R2"):
            out[k + "_err"] = float(a[k + "_err"])
        out["ok"] = float(a["ok"]) == 1
        out["source"] = "fit: " + os.path.basename(path)
        out["chi2"] = float(a["reduced_chi2"])
    return out


def f_of_R(R, p):
    return (1 - p["c1"] * np.exp(-R / p["R1"])) * (1 + p["c2"] * np.exp(-R / p["R2"]))


def select(d, mask):
    return {k: (v[mask] if isinstance(v, np.ndarray) else [s for s, ok in zip(v, mask) if ok]) for k, v in d.items()}


def reference_flow(d):
    """The most common (rho, P0, gammadot, g) among tethered members."""
    keys = list(zip(d["rho"], d["P0"], d["gammadot"], d["g"]))
    if not keys:
        return None
    vals, counts = np.unique(np.array(keys), axis=0, return_counts=True)
    return tuple(vals[np.argmax(counts)])


def at_flow(d, flow):
    return ((d["rho"] == flow[0]) & (d["P0"] == flow[1]) & (d["gammadot"] == flow[2]) & (d["g"] == flow[3])
            & (d["mu_i"] == d["mu"]))


def flow_text(flow):
    return f"$\\rho$ = {flow[0]:g} kg/m$^3$, $P_0$ = {flow[1]:g} Pa, $\\dot\\gamma$ = {flow[2]:g} 1/s, g = {flow[3]:g}"


def save(fig, outdir, name):
    os.makedirs(outdir, exist_ok=True)
    for ext in ("png", "pdf"):
        fig.savefig(os.path.join(outdir, f"{name}.{ext}"), dpi=160)
    plt.close(fig)
    print(f"wrote {os.path.join(outdir, name)}.png and .pdf")


def log_R(ax, ticks=(0.5, 1, 2, 4, 8)):
    """Log axis in R with plain tick labels."""
    ax.set_xscale("log")
    ax.set_xticks(ticks)
    ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("$R = d_i / d$")


def tethered_at_reference(d):
    """Tethered members, their reference flow (None without members) and those at it."""
    t = select(d, d["tethered"] == 1)
    flow = reference_flow(t)
    return t, flow, (select(t, at_flow(t, flow)) if flow is not None else t)


def empty(ax, what):
    ax.text(0.5, 0.5, f"no finished members for\n{what}", ha="center", va="center", fontsize=8, transform=ax.transAxes)


def shade_sink(ax, y0=1.0):
    lo, hi = ax.get_ylim()
    ax.axhspan(min(lo, y0), y0, color="0.9", zorder=0, lw=0)
    ax.axhline(y0, color="0.4", lw=0.8)
    ax.set_ylim(lo, hi)


def replica_means(x, y, e):
    """Inverse-variance means of the members that share an x (replicas: other bed seeds), with
    their standard errors; where a member has no positive error, the plain mean (error NaN)."""
    ux = np.unique(x)
    my, me = np.empty(len(ux)), np.empty(len(ux))
    for i, v in enumerate(ux):
        s = x == v
        w = np.where(e[s] > 0, 1.0 / np.where(e[s] > 0, e[s], 1.0) ** 2, 0.0)
        if np.all(w > 0):
            my[i], me[i] = np.sum(w * y[s]) / np.sum(w), 1.0 / np.sqrt(np.sum(w))
        else:
            my[i], me[i] = np.mean(y[s]), np.nan
    return ux, my, me


def by_value(ax, d, key, ycol, fmt_label, x="R", errors=True):
    """One series per value of d[key]; where several members share an x (replicas), each member is
    a faint point and the line joins their inverse-variance means."""
    vals = sorted(set(d[key]))
    colors = plt.cm.viridis(np.linspace(0.0, 0.9, max(len(vals), 1)))
    for k, v in enumerate(vals):
        s = d[key] == v
        xs, ys, es = d[x][s], d[ycol][s], d[ycol + "_err"][s]
        ux, my, me = replica_means(xs, ys, es)
        replicas = len(ux) < len(xs)
        if replicas:
            ax.errorbar(xs, ys, yerr=es if errors else None, fmt=MARKERS[k % len(MARKERS)], color=colors[k], ms=3,
                        lw=0.5, capsize=1, alpha=0.3)
        ax.errorbar(ux, my, yerr=me if errors else None, fmt=MARKERS[k % len(MARKERS)] + "-", color=colors[k], ms=5,
                    lw=0.8, capsize=2, label=fmt_label(v) + (" (mean of replicas)" if replicas else ""))
    return vals, colors


def fig2a(d, outdir, fit):
    t, flow, ref = tethered_at_reference(d)
    fig, (ax, ins) = plt.subplots(1, 2, figsize=(9.0, 4.0), constrained_layout=True,
                                  gridspec_kw={"width_ratios": [3, 2]})
    if flow is None:
        empty(ax, "Fig. 2a")
        return save(fig, outdir, "fig2a")
    one = select(ref, ref["R_rho"] == 1)
    if len(one["R"]) == 0:
        one = ref
    order = np.argsort(one["R"])
    ax.errorbar(one["R"][order], one["force"][order], yerr=one["force_err"][order], fmt="o", ms=5, capsize=2,
                label="$F$ (tethered intruder)")
    R = np.logspace(np.log10(0.4), np.log10(10), 100)
    d0 = np.nanmedian(one["d"])
    weight = flow[0] * np.pi / 6 * (R * d0) ** 3 * flow[3]
    ax.plot(R, weight, "k--", lw=1, label="$m_i g$ ($\\rho_i = \\rho$)")
    log_R(ax)
    ax.set_yscale("log")
    ax.set_ylabel("force (N)")
    ax.set_title("Fig. 2a: " + flow_text(flow), fontsize=7)
    ax.legend(fontsize=7, loc="upper left")
    vals, colors = by_value(ins, ref, "R_rho", "force", lambda v: f"$R_\\rho$ = {v:g}")
    for k, v in enumerate(vals):
        ins.plot(R, v * weight, "--", color=colors[k], lw=0.6)
    log_R(ins)
    ins.set_yscale("log")
    ins.set_ylabel("force (N)")
    ins.set_title("inset: $F$ for $0.5 \\leq R_\\rho \\leq 3$ (dashed: their $m_i g$)", fontsize=7)
    ins.legend(fontsize=6, loc="upper left")
    save(fig, outdir, "fig2a")


def fig2b(d, outdir, fit):
    t, flow, ref = tethered_at_reference(d)
    fig, ax = plt.subplots(figsize=(5.2, 4.2), constrained_layout=True)
    if flow is None:
        empty(ax, "Fig. 2b")
        return save(fig, outdir, "fig2b")
    by_value(ax, ref, "R_rho", "f_over_mg", lambda v: f"$R_\\rho$ = {v:g}")
    log_R(ax)
    shade_sink(ax)
    ax.set_ylabel("$F / m_i g$")
    ax.set_title("Fig. 2b: " + flow_text(flow) + "\nshaded: $F < m_i g$ (sinks)", fontsize=7)
    ax.legend(fontsize=7)
    save(fig, outdir, "fig2b")


def fig2c(d, outdir, fit):
    t = select(d, (d["tethered"] == 1) & (d["mu_i"] == d["mu"]))
    fig, ax = plt.subplots(figsize=(5.2, 4.2), constrained_layout=True)
    if len(t["R"]) == 0:
        empty(ax, "Fig. 2c")
        return save(fig, outdir, "fig2c")
    flow = reference_flow(t)
    t = select(t, (t["P0"] == flow[1]) & (t["gammadot"] == flow[2]) & (t["g"] == flow[3]))
    rr = sorted(set(t["R_rho"]))
    colors = plt.cm.plasma(np.linspace(0.0, 0.85, max(len(rr), 1)))
    combos = sorted(set(zip(t["rho"], t["rho_i"])))
    for (rho, rho_i) in combos:
        s = (t["rho"] == rho) & (t["rho_i"] == rho_i)
        k = rr.index(t["R_rho"][s][0])
        order = np.argsort(t["R"][s])
        ax.errorbar(t["R"][s][order], t["f_over_mg"][s][order], yerr=t["f_over_mg_err"][s][order],
                    fmt=MARKERS[combos.index((rho, rho_i)) % len(MARKERS)] + "-", color=colors[k], ms=5, lw=0.7,
                    capsize=2, label=f"$R_\\rho$ = {rho_i / rho:g} ($\\rho$ = {rho:g}, $\\rho_i$ = {rho_i:g})")
    log_R(ax)
    shade_sink(ax)
    ax.set_ylabel("$F / m_i g$")
    ax.set_title("Fig. 2c: varying $\\rho$ and $\\rho_i$ (colour: $R_\\rho$)", fontsize=8)
    ax.legend(fontsize=5.5)
    save(fig, outdir, "fig2c")


def fig2d(d, outdir, fit):
    t = select(d, (d["tethered"] == 1) & (d["mu_i"] == d["mu"]) & (d["R_rho"] == 1))
    fig, (ax, ins) = plt.subplots(1, 2, figsize=(9.0, 4.0), constrained_layout=True,
                                  gridspec_kw={"width_ratios": [3, 2]})
    if len(t["R"]) == 0:
        empty(ax, "Fig. 2d")
        return save(fig, outdir, "fig2d")
    flows = sorted(set(zip(t["P0"], t["gammadot"], t["g"])))
    colors = plt.cm.viridis(np.linspace(0.0, 0.9, max(len(flows), 1)))
    for k, (P, G, g) in enumerate(flows):
        s = (t["P0"] == P) & (t["gammadot"] == G) & (t["g"] == g)
        order = np.argsort(t["R"][s])
        ax.errorbar(t["R"][s][order], t["f_over_mg"][s][order], yerr=t["f_over_mg_err"][s][order],
                    fmt=MARKERS[k % len(MARKERS)] + "-", color=colors[k], ms=4, lw=0.7, capsize=2,
                    label=f"$P_0$ = {P:g}, $\\dot\\gamma$ = {G:g}, g = {g:g}")
    log_R(ax)
    shade_sink(ax)
    ax.set_ylabel("$F / m_i g$")
    ax.set_title("Fig. 2d: varying $P_0$ (Pa), $\\dot\\gamma$ (1/s), g (m/s$^2$); $R_\\rho$ = 1", fontsize=8)
    ax.legend(fontsize=5.5, loc="lower center", ncol=2)
    s = (t["R"] >= 1.4) & (t["R"] <= 1.6)
    if s.any():
        ins.errorbar(t["I"][s], t["f_over_mg"][s], yerr=t["f_over_mg_err"][s], fmt="o", ms=4, capsize=2)
        ins.set_xscale("log")
    else:
        empty(ins, "1.4 <= R <= 1.6")
    ins.axhline(1, color="0.4", lw=0.6)
    ins.set_xlabel("$I$ (at the intruder's height)")
    ins.set_ylabel("$F / m_i g$")
    ins.set_title("inset: $1.4 \\leq R \\leq 1.6$", fontsize=8)
    save(fig, outdir, "fig2d")


def fig3a(d, outdir, fit):
    t = select(d, d["tethered"] == 1)
    frictionless = t["mu_i"] != t["mu"]
    quasistatic = (t["I"] < 0.01) & ~frictionless
    main = ~frictionless & ~quasistatic
    fig, (ax, ins) = plt.subplots(1, 2, figsize=(9.6, 4.2), constrained_layout=True,
                                  gridspec_kw={"width_ratios": [3, 2]}, sharey=True)
    R = np.logspace(np.log10(0.42), np.log10(10), 200)
    m = select(t, main)
    if len(m["R"]):
        ax.errorbar(m["R"], m["f_over_buoyancy"], yerr=m["f_over_buoyancy_err"], fmt="o", ms=3.5, capsize=1.5,
                    alpha=0.75, label=f"{len(m['R'])} tethered members")
        ux, my, me = replica_means(m["R"], m["f_over_buoyancy"], m["f_over_buoyancy_err"])
        if len(ux) < len(m["R"]):
            ax.errorbar(ux, my, yerr=me, fmt="s", color="k", mfc="white", ms=5, capsize=2, zorder=5,
                        label="inverse-variance mean per $R$")
    else:
        empty(ax, "Fig. 3a")
    label = fit["source"]
    if fit.get("ok") and "c1_err" in fit:
        def pe(k, sym):
            e = fit[k + "_err"]
            return f"{sym} = {fit[k]:.2f}" + (f"$\\pm${e:.2f}" if e > 0 else " (fixed)")
        label += (": " + pe("c1", "$c_1$") + ", " + pe("c2", "$c_2$") + ",\n" + pe("R1", "$R_1$") + ", " +
                  pe("R2", "$R_2$") + f", $\\chi^2$/dof = {fit['chi2']:.2f}")
    if fit.get("ok"):
        ax.plot(R, f_of_R(R, fit), "k-", lw=1.3, label="$f(R)$, " + label)
        ax.plot(R, 1 - fit["c1"] * np.exp(-R / fit["R1"]), "k--", lw=0.8, label="$1 - c_1 e^{-R/R_1}$")
        ax.plot(R, 1 + fit["c2"] * np.exp(-R / fit["R2"]), "k:", lw=0.9, label="$1 + c_2 e^{-R/R_2}$")
    if fit["source"].startswith("fit"):
        ax.plot(R, f_of_R(R, PAPER), color="tab:red", lw=0.8, alpha=0.7, label="paper's $f(R)$")
    ax.axhline(1, color="0.6", lw=0.6)
    log_R(ax)
    ax.set_ylabel("$F / \\phi \\rho g V_i$")
    ax.set_title("Fig. 3a: all tethered members (varying $\\rho_i$, $\\rho$, $P_0$, $\\dot\\gamma$, g)", fontsize=8)
    ax.legend(fontsize=5.5, loc="upper right")
    for sel, fmt, lab in ((quasistatic, "s", "I < 0.01"), (frictionless, "^", "$\\mu_i$ = 0")):
        s = select(t, sel)
        if len(s["R"]):
            ins.errorbar(s["R"], s["f_over_buoyancy"], yerr=s["f_over_buoyancy_err"], fmt=fmt, ms=4, capsize=1.5,
                         label=lab)
    if fit.get("ok"):
        ins.plot(R, f_of_R(R, fit), "k-", lw=0.8)
    ins.axhline(1, color="0.6", lw=0.5)
    log_R(ins)
    ins.set_title("inset: extreme cases (line: $f(R)$ as left)", fontsize=8)
    if quasistatic.any() or frictionless.any():
        ins.legend(fontsize=7)
    else:
        empty(ins, "the extreme cases (I < 0.01, mu_i = 0)")
    save(fig, outdir, "fig3a")


def fig3b(d, outdir, fit):
    t = select(d, (d["tethered"] == 1) & np.isfinite(d["contact_ratio"]))
    fig, ax = plt.subplots(figsize=(5.2, 4.2), constrained_layout=True)
    if len(t["R"]) == 0:
        empty(ax, "Fig. 3b")
        return save(fig, outdir, "fig3b")
    flows = sorted(set(zip(t["P0"], t["gammadot"])))
    colors = plt.cm.viridis(np.linspace(0.0, 0.9, max(len(flows), 1)))
    for k, (P, G) in enumerate(flows):
        s = (t["P0"] == P) & (t["gammadot"] == G)
        R, y, e = t["R"][s], t["contact_ratio"][s], t["contact_ratio_err"][s]
        order = np.argsort(R)
        ax.errorbar(R[order], y[order], yerr=e[order], fmt=MARKERS[k % len(MARKERS)] + "-", color=colors[k], ms=5,
                    lw=0.8, capsize=2, label=f"$P_0$ = {P:g} Pa, $\\dot\\gamma$ = {G:g} 1/s")
    log_R(ax)
    ax.set_ylabel("$N_c / N_n$")
    ax.set_title("Fig. 3b: contacting / nearby neighbours (centres within $d + d_i/2$)", fontsize=8)
    ax.legend(fontsize=6)
    save(fig, outdir, "fig3b")


def fig4a(d, outdir, fit):
    t = select(d, (d["tethered"] == 0) & np.isfinite(d["classification"]))
    fig, ax = plt.subplots(figsize=(5.2, 4.4), constrained_layout=True)
    R = np.logspace(np.log10(0.4), np.log10(10), 200)
    phi = fit["phi"]
    ax.plot(R, PAPER["phi"] * f_of_R(R, PAPER), "k-", lw=1.2, label="$R_\\rho = \\phi f(R)$, paper ($\\phi$ = 0.55)")
    if fit["source"].startswith("fit") and fit.get("ok"):
        ax.plot(R, phi * f_of_R(R, fit), "k--", lw=1, label=f"$R_\\rho = \\phi f(R)$, {fit['source']} ($\\phi$ = {phi:.3f})")
    model = fit if fit.get("ok") else PAPER
    agree = decided = 0
    for cls, fmt, lab in ((1, "^", "rise"), (-1, "v", "sink"), (0, "o", "neutral")):
        s = t["classification"] == cls
        if s.any():
            ax.plot(t["R"][s], t["R_rho"][s], fmt, ms=7, mfc="none" if cls == 0 else None, label=lab)
        if cls != 0:
            pred = np.sign(model["phi"] * f_of_R(t["R"][s], model) - t["R_rho"][s])
            agree += int(np.sum(pred == cls))
            decided += int(s.sum())
    if len(t["R"]) == 0:
        empty(ax, "Fig. 4a")
    log_R(ax)
    ax.set_ylabel("$R_\\rho = \\rho_i / \\rho$")
    ax.set_ylim(0, (max(3.0, float(np.nanmax(t["R_rho"]))) if len(t["R"]) else 3.0) + 0.9)
    ax.set_title(f"Fig. 4a: {len(t['R'])} untethered members; {agree} of {decided} risers/sinkers on the predicted "
                 "side", fontsize=8)
    ax.legend(fontsize=6, loc="upper center", ncol=3)
    save(fig, outdir, "fig4a")


def fig1b(rheology, outdir):
    if not rheology:
        print("Fig. 1b needs --rheology TABLE (from segforce rheology); skipped")
        return
    script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts", "plot_rheology.py")
    os.makedirs(outdir, exist_ok=True)
    subprocess.run([sys.executable, script, rheology, "-o", os.path.join(outdir, "fig1b")], check=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("tables", nargs="*", help="campaign results tables (segforce campaign)")
    ap.add_argument("--fit", help="fit file of segforce fit (default: the paper's f(R))")
    ap.add_argument("--rheology", help="rheology table (segforce rheology) for Fig. 1b")
    ap.add_argument("--fig", nargs="+", default=["all"], help="figures: " + " ".join(FIGURES) + " or all")
    ap.add_argument("-o", "--outdir", help="output folder (default: the first table's folder + /figures)")
    args = ap.parse_args()
    figs = FIGURES if "all" in args.fig else args.fig
    bad = [f for f in figs if f not in FIGURES]
    if bad:
        sys.exit(f"paper_figures: unknown figure(s) {' '.join(bad)}; known: {' '.join(FIGURES)}")
    first = args.tables[0] if args.tables else (args.rheology or ".")
    outdir = args.outdir or os.path.join(os.path.dirname(os.path.abspath(first)), "figures")
    if "1b" in figs:
        fig1b(args.rheology, outdir)
    rest = [f for f in figs if f != "1b"]
    if not rest:
        return
    if not args.tables:
        sys.exit("paper_figures: figures other than 1b need at least one campaign table")
    d = read_tables(args.tables)
    fit = read_fit(args.fit)
    draw = {"2a": fig2a, "2b": fig2b, "2c": fig2c, "2d": fig2d, "3a": fig3a, "3b": fig3b, "4a": fig4a}
    for f in rest:
        draw[f](d, outdir, fit)


if __name__ == "__main__":
    main()
