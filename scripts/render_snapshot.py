"""Renders one segforce snapshot as spheres, with ParaView (docs/output-format.md, "Snapshots").

    pvpython scripts/render_snapshot.py out/NAME_snapshots/NAME.xmf picture.png [STEP] [--contacts]

STEP: index of the snapshot in the XDMF time series (default: the last). Spheres are Glyphs scaled
by `radius` (factor 2: the glyph is a unit-diameter sphere) and coloured by the x velocity, the
walls grey; the view looks along +y at the x-z plane, the plane of shear. With --contacts the
contact network is drawn as lines coloured by normal force, over smaller spheres (pairs across
the periodic boundary, which would cross the box, are left out). Without a display (a server), run it
under xvfb-run: `xvfb-run -a pvpython scripts/render_snapshot.py ...`.
"""
import sys

from paraview.simple import (XDMFReader, Glyph, Threshold, CellSize, Show, GetActiveViewOrCreate, ColorBy,
                             ResetCamera, Render, SaveScreenshot)

args = [a for a in sys.argv[1:] if not a.startswith("--")]
network = "--contacts" in sys.argv
if len(args) < 2:
    sys.exit(__doc__)
xmf, png = args[0], args[1]
reader = XDMFReader(FileNames=[xmf])
times = list(reader.TimestepValues) or [0.0]
t = times[int(args[2])] if len(args) > 2 else times[-1]
view = GetActiveViewOrCreate("RenderView")
view.ViewSize = [1200, 900]
view.ViewTime = t
view.OrientationAxesVisibility = 1
reader.UpdatePipeline(t)

# Thresholds on the particle arrays pick the particle block (the contact block has none of them).
particles = reader
moving = Threshold(Input=particles, Scalars=["POINTS", "kind"])
moving.LowerThreshold, moving.UpperThreshold = 0, 0
walls = Threshold(Input=particles, Scalars=["POINTS", "kind"])
walls.LowerThreshold, walls.UpperThreshold = 1, 2
intruder = Threshold(Input=particles, Scalars=["POINTS", "kind"])
intruder.LowerThreshold, intruder.UpperThreshold = 3, 3
for source, colour in ((moving, None), (walls, [0.6, 0.6, 0.6]), (intruder, [0.9, 0.1, 0.1])):
    g = Glyph(Input=source, GlyphType="Sphere")
    g.ScaleArray = ["POINTS", "radius"]
    g.ScaleFactor = 0.5 if network and colour is None else 2.0  # small bed spheres under the network
    g.GlyphMode = "All Points"
    g.GlyphType.ThetaResolution = 16
    g.GlyphType.PhiResolution = 16
    shown = Show(g, view)
    if colour is None:
        ColorBy(shown, ("POINTS", "velocity", "X"))
        shown.SetScalarBarVisibility(view, True)
    else:
        shown.ColorArrayName = ["POINTS", ""]
        shown.AmbientColor = shown.DiffuseColor = colour
if network:
    lines = Threshold(Input=reader, Scalars=["CELLS", "normal_force"])
    lines.LowerThreshold, lines.UpperThreshold = -1e300, 1e300
    # A pair across the periodic boundary joins the two stored centres across the box: drop the
    # lines longer than two of the largest radii.
    r_max = reader.PointData["radius"].GetRange()[1]
    sized = CellSize(Input=lines)
    sized.ComputeLength, sized.ComputeArea, sized.ComputeVolume, sized.ComputeVertexCount = 1, 0, 0, 0
    short = Threshold(Input=sized, Scalars=["CELLS", "Length"])
    short.LowerThreshold, short.UpperThreshold = 0, 2.2 * r_max
    shown = Show(short, view)
    ColorBy(shown, ("CELLS", "normal_force"))
    shown.SetScalarBarVisibility(view, True)
    shown.LineWidth = 3.0
view.CameraPosition = [0, -1, 0]
view.CameraViewUp = [0, 0, 1]
view.CameraFocalPoint = [0, 0, 0]
ResetCamera(view)
Render(view)
SaveScreenshot(png, view, ImageResolution=[1200, 900])
print("wrote %s (t = %g s)" % (png, t))
