"""ParaView's own XDMF readers open segforce's snapshot index (run with pvpython, headless).

Usage: pvpython xdmf_paraview.py SEGFORCE_EXE WORK_DIR
Runs a tiny shear cell with snapshots and the contact network, opens NAME.xmf with the XDMF
reader (and the Xdmf3 reader), and checks the time steps, the number of particles, the arrays a
Glyph needs (radius) and the contact network's lines with their normal force.
"""
import os
import shutil
import subprocess
import sys

from paraview import servermanager
from paraview.simple import XDMFReader, Xdmf3ReaderS, UpdatePipeline

exe, work = sys.argv[1], sys.argv[2]
shutil.rmtree(work, ignore_errors=True)
os.makedirs(work)
with open(os.path.join(work, "cell.toml"), "w") as f:
    f.write("[run]\noutput = \"cell.h5\"\nsettle_time = 0.02\nshear_time = 0.02\nprogress = false\n"
            "[bed]\nlength = 6\nwidth = 6\nheight = 10\n[shear]\npressure = 600\n"
            "[output]\nsnapshot_interval = 0.01\ncontacts = true\n")
subprocess.run([exe, "run", "cell.toml", "-q"], cwd=work, check=True, capture_output=True)
xmf = os.path.join(work, "cell_snapshots", "cell.xmf")
failures = []

r = XDMFReader(FileNames=[xmf])
times = list(r.TimestepValues)
if len(times) != 5:
    failures.append("time steps: %s" % times)
for t in times:
    r.UpdatePipeline(t)
    data = servermanager.Fetch(r)
    blocks = [data.GetBlock(k) for k in range(data.GetNumberOfBlocks())]
    names = [data.GetMetaData(k).Get(data.NAME()) for k in range(data.GetNumberOfBlocks())]
    # the reader names the blocks of step k "particles[k]", "contacts[k]"
    particles = next(b for b, m in zip(blocks, names) if m.startswith("particles"))
    contacts = next(b for b, m in zip(blocks, names) if m.startswith("contacts"))
    n = particles.GetNumberOfPoints()
    if n < 300 or particles.GetNumberOfCells() != n:
        failures.append("t = %g: %d points, %d vertex cells" % (t, n, particles.GetNumberOfCells()))
    for a in ("radius", "velocity", "angular_velocity", "kind", "contacts", "gid"):
        if particles.GetPointData().GetArray(a) is None:
            failures.append("t = %g: no point array %s" % (t, a))
    radius = particles.GetPointData().GetArray("radius").GetRange()
    if not (0.002 < radius[0] <= radius[1] < 0.003):
        failures.append("t = %g: radius range %s" % (t, radius))
    if contacts.GetCellData().GetArray("normal_force") is None:
        failures.append("t = %g: no normal_force on the contact lines" % t)
r3 = Xdmf3ReaderS(FileName=[xmf])
r3.UpdatePipeline(times[-1])
if r3.GetDataInformation().GetNumberOfPoints() == 0:
    failures.append("Xdmf3 reader: no points")
print("ParaView read %d time steps, %d particles at the last" % (len(times), n))
if failures:
    print("\n".join("FAIL: " + f for f in failures))
    sys.exit(1)
shutil.rmtree(work, ignore_errors=True)
print("all checks passed")
