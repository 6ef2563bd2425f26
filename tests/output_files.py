#!/usr/bin/python3
"""segforce's files read without segforce (docs/output-format.md), and back.

Runs two tiny jobs with the segforce executable (a shear cell with snapshots and the contact
network, a tethered intruder), then checks with h5py, numpy and xml.etree only:
  - the result files follow the documented layout: run metadata, the resolved case, a `unit`
    attribute on every dataset and NAME_unit next to dimensional attributes, consistent lengths;
  - every value h5py reads equals what `segforce summary --json` (segforce's own reader) reports;
  - snapshot files: arrays, kinds, contact pairs that index the particle rows;
  - the XDMF index against its schema: each DataItem points to an existing dataset of that shape
    and number type, times increase, the topologies are ParaView's Polyvertex / Polyline;
  - a checkpoint rewritten by h5py (every array and attribute re-created by numpy / h5py, strings
    variable-length as h5py makes them) is accepted by `segforce run --restart` and the
    continued run equals the one continued from the original, bit for bit.
Usage: output_files.py SEGFORCE_EXE WORK_DIR
"""
import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import h5py
import numpy as np

EXE, WORK = sys.argv[1], sys.argv[2]
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what)


def run(*args, expect=0):
    p = subprocess.run([EXE, *args], cwd=WORK, capture_output=True, text=True)
    if p.returncode != expect:
        print(p.stdout, p.stderr)
        sys.exit("segforce %s: exit %d, expected %d" % (" ".join(args), p.returncode, expect))
    return p


def write_case(name, text):
    with open(os.path.join(WORK, name), "w") as f:
        f.write(text)
    return name


shutil.rmtree(WORK, ignore_errors=True)
os.makedirs(WORK)
CELL = "[bed]\nlength = 6\nwidth = 6\nheight = 10\nseed = 2\n[shear]\npressure = 600\ngammadot = 10\n"
shear = write_case("shear.toml", "[run]\noutput = \"shear.h5\"\nsettle_time = 0.02\nshear_time = 0.04\n"
                   "sample_interval = 0.005\nprofile_interval = 0.002\nprogress = false\n" + CELL +
                   "[output]\nsnapshot_interval = 0.02\ncontacts = true\ncheckpoint_interval = 0.03\n"
                   "keep_checkpoint = true\n")
intruder = write_case("intruder.toml", "[run]\noutput = \"intruder.h5\"\nsettle_time = 0.02\nshear_time = 0.02\n"
                      "progress = false\n" + CELL + "[intruder]\nsize_ratio = 2\nmeasure_time = 0.03\nmin_time = 0\n"
                      "target_rel_error = 0\n")
run("run", shear, "-q")
run("run", intruder, "-q")


# --- result files --------------------------------------------------------------------------
def attrs(obj):
    out = {}
    for k, v in obj.attrs.items():
        out[k] = v.decode() if isinstance(v, bytes) else (v.item() if hasattr(v, "item") else v)
    return out


for name, job, groups in (("shear.h5", "shear", ("/timeseries", "/profiles", "/samples", "/results")),
                          ("intruder.h5", "intruder", ("/intruder", "/results"))):
    path = os.path.join(WORK, name)
    check(os.path.exists(path) and not os.path.exists(path + ".part"), name + ": committed")
    with h5py.File(path, "r") as f:
        root = attrs(f)
        for key in ("format", "format_version", "job", "segforce_version", "git_commit", "backend", "device",
                    "threads", "host", "started", "finished", "wall_time", "status", "checkpoint", "restarts"):
            check(key in root, "%s: root attribute %s" % (name, key))
        check(root.get("format") == "segforce-result", name + ": format")
        check(root.get("job") == job, name + ": job")
        check(root.get("status") == "finished", name + ": status")
        check(root.get("wall_time_unit") == "s", name + ": wall_time_unit")
        case = attrs(f["/case"])
        check(case.get("dt_unit") == "s" and case.get("dt", 0) > 0, name + ": /case dt with unit")
        check(case.get("bed.length") == "6 d", name + ": resolved case field with unit (bed.length = %r)"
              % case.get("bed.length"))
        for g in groups:
            check(g in f, "%s: group %s" % (name, g))

        def visit(p, obj):
            if isinstance(obj, h5py.Dataset):
                check("unit" in obj.attrs, "%s: /%s has a unit attribute" % (name, p))
        f.visititems(visit)
        for group in ("/results", "/case", "/profiles"):
            if group not in f:
                continue
            for k, v in f[group].attrs.items():
                if k.endswith("_unit"):
                    check(k[:-5] in f[group].attrs, "%s: %s@%s belongs to an attribute" % (name, group, k))
        if job == "shear":
            n = {len(f["/timeseries/" + k]) for k in f["/timeseries"]}
            check(len(n) == 1 and n.pop() > 0, name + ": time series of one length")
            check(f["/profiles/z"].shape == f["/profiles/packing_fraction"].shape, name + ": profile lengths")
        else:
            check(f["/intruder/time"].shape == f["/intruder/z"].shape, name + ": intruder series lengths")
    # h5py and segforce's own reader agree on every attribute
    summary = json.loads(run("summary", name, "--json").stdout)
    with h5py.File(path, "r") as f:
        for key, group in (("run", "/"), ("case", "/case"), ("results", "/results")):
            if group not in f:
                continue
            mine = attrs(f[group])
            for k, v in summary[key].items():
                check(k in mine and mine[k] == v,
                      "%s: %s.%s: h5py %r, summary %r" % (name, key, k, mine.get(k), v))

# --- snapshots -----------------------------------------------------------------------------
snapdir = os.path.join(WORK, "shear_snapshots")
files = sorted(x for x in os.listdir(snapdir) if x.endswith(".h5"))
check(len(files) == 4, "shear: 4 snapshots (t = 0, 0.02, 0.04, 0.06 s), got %d" % len(files))
with h5py.File(os.path.join(snapdir, files[-1]), "r") as f:
    n = f.attrs["particles"]
    pos = f["/particles/position"][...]
    check(pos.shape == (n, 3) and pos.dtype == np.float64, "snapshot position (N, 3) float64")
    check(f["/particles/position"].attrs["unit"] == b"m" or f["/particles/position"].attrs["unit"] == "m",
          "position in m")
    kind = f["/particles/kind"][...]
    check(kind.dtype == np.uint8 and set(np.unique(kind)) <= {0, 1, 2, 3}, "kinds 0..3")
    check((kind == 1).any() and (kind == 2).any() and (kind == 0).any(), "mobile, frozen and rigid spheres")
    check(np.all(f["/particles/gid"][...] == np.arange(n)), "rows in gid order")
    pairs = f["/contacts/pairs"][...]
    fn = f["/contacts/normal_force"][...]
    check(pairs.shape[1] == 2 and len(pairs) == len(fn) and len(pairs) > 0, "contact network: pairs and forces")
    check(np.all(pairs[:, 0] < pairs[:, 1]) and pairs.max() < n, "pairs: gid_i < gid_j, rows of the snapshot")
    count = np.bincount(pairs.ravel(), minlength=n)
    check(np.array_equal(count, f["/particles/contacts"][...]), "per-particle contact counts match the pairs")
    check(np.median(fn) > 0, "normal forces mostly repulsive")

# --- XDMF schema ---------------------------------------------------------------------------
TYPES = {("Float", "8"): np.float64, ("Float", "4"): np.float32, ("Int", "8"): np.int64, ("Int", "4"): np.int32,
         ("UChar", "1"): np.uint8}
xmf = os.path.join(snapdir, "shear.xmf")
tree = ET.parse(xmf).getroot()
check(tree.tag == "Xdmf" and tree.get("Version") in ("2.0", "3.0"), "XDMF root")
series = tree.find("Domain/Grid")
check(series.get("GridType") == "Collection" and series.get("CollectionType") == "Temporal", "temporal collection")
steps = series.findall("Grid")
check(len(steps) == len(files), "one grid per snapshot file")
times = []
for step in steps:
    times.append(float(step.find("Time").get("Value")))
    grids = step.findall("Grid") if step.get("GridType") == "Collection" else [step]
    for g in grids:
        topo = g.find("Topology")
        kind = topo.get("TopologyType")
        check(kind in ("Polyvertex", "Polyline"), "topology " + str(kind))
        geo = g.find("Geometry")
        check(geo.get("GeometryType") == "XYZ", "geometry XYZ")
        items = [(g.get("Name"), "geometry", geo.find("DataItem"))]
        items += [(g.get("Name"), a.get("Name"), a.find("DataItem")) for a in g.findall("Attribute")]
        if topo.find("DataItem") is not None:
            items.append((g.get("Name"), "topology", topo.find("DataItem")))
        npoints = int(geo.find("DataItem").get("Dimensions").split()[0])
        for grid, what, item in items:
            dims = tuple(int(x) for x in item.get("Dimensions").split())
            if item.get("Format") == "XML":  # the placeholder of a snapshot without contacts
                check(grid == "contacts" and dims in ((1, 2), (1,)), "inline data only as the empty network's stand-in")
                continue
            fname, dset = item.text.strip().split(":")
            check(item.get("Format") == "HDF", "%s %s: HDF data" % (grid, what))
            with h5py.File(os.path.join(snapdir, fname), "r") as f:
                check(dset in f, "%s %s: %s in %s" % (grid, what, dset, fname))
                d = f[dset]
                check(d.shape == dims, "%s %s: shape %s vs Dimensions %s" % (grid, what, d.shape, dims))
                want = TYPES.get((item.get("NumberType"), item.get("Precision")))
                check(want is not None and d.dtype == want, "%s %s: dtype %s vs %s/%s" % (
                    grid, what, d.dtype, item.get("NumberType"), item.get("Precision")))
        if kind == "Polyvertex":
            check(int(topo.get("NumberOfElements")) == npoints and topo.get("NodesPerElement") == "1",
                  "Polyvertex: one vertex cell per particle")
            for a in g.findall("Attribute"):
                check(a.get("Center") == "Node", "particle attributes on nodes")
            names = {a.get("Name") for a in g.findall("Attribute")}
            check({"radius", "velocity", "angular_velocity", "kind", "contacts"} <= names, "particle attributes")
        else:
            check(topo.get("NodesPerElement") == "2", "Polyline: segments")
            check(all(a.get("Center") == "Cell" for a in g.findall("Attribute")), "contact attributes on cells")
check(times == sorted(times) and len(set(times)) == len(times), "times increase")

# --- a checkpoint rewritten by h5py, continued by segforce -----------------------------------
ckpt = os.path.join(WORK, "shear.checkpoint.h5")
copy = os.path.join(WORK, "copy.checkpoint.h5")
with h5py.File(ckpt, "r") as src, h5py.File(copy, "w") as dst:
    def rewrite(name, obj):
        if isinstance(obj, h5py.Dataset):
            d = dst.create_dataset(name, data=obj[...])
        else:
            d = dst.require_group(name)
        for k, v in obj.attrs.items():
            d.attrs[k] = v.decode() if isinstance(v, bytes) else v
    for k, v in src.attrs.items():
        dst.attrs[k] = v.decode() if isinstance(v, bytes) else v
    src.visititems(rewrite)
# Both continue from the run's final checkpoint (kept): nothing is left to step, so the results
# are made again from the checkpoint's accumulators alone; they must agree bit for bit.
a = run("run", shear, "-q", "--restart", "shear.checkpoint.h5", "-o", "from_original.h5")
b = run("run", shear, "-q", "--restart", "copy.checkpoint.h5", "-o", "from_copy.h5")
with h5py.File(os.path.join(WORK, "from_original.h5"), "r") as fa, h5py.File(os.path.join(WORK, "from_copy.h5"), "r") as fb:
    for p in ("/timeseries/kinetic_energy", "/profiles/sigma_zz", "/samples/bulk_mu"):
        check(np.array_equal(fa[p][...], fb[p][...]), "continued from the h5py copy: %s identical" % p)
    check(attrs(fa["/results"]) == attrs(fb["/results"]), "continued from the h5py copy: results identical")
    check(attrs(fb).get("restarted_from", "").endswith("copy.checkpoint.h5"), "restarted_from recorded")

if failures:
    print("%d checks failed" % len(failures))
    sys.exit(1)
print("all checks passed (%s)" % WORK)
shutil.rmtree(WORK, ignore_errors=True)
