"""Writes this small AvaFrame-style avalanche folder (needs numpy and pyshp, which AvaFrame's
environment has): a 30° slope 300 m long onto a flat run-out, 10 m cells, in MGI Austria Lambert
(AvaFrame's test CRS); one 60 × 60 m release 1 m thick (slope-normal), a forest (resistance area)
at the foot of the slope and the AIMEC path down the middle. `avaframe_sample.ron` beside this folder runs it."""
import pathlib
import shutil

import numpy as np
import shapefile

HERE = pathlib.Path(__file__).parent
WKT = ('PROJCS["MGI_Austria_Lambert",GEOGCS["GCS_MGI",DATUM["D_MGI",SPHEROID["Bessel_1841",6377397.155,299.1528128]],'
       'PRIMEM["Greenwich",0],UNIT["Degree",0.017453292519943295]],PROJECTION["Lambert_Conformal_Conic"],'
       'PARAMETER["standard_parallel_1",49],PARAMETER["standard_parallel_2",46],PARAMETER["latitude_of_origin",47.5],'
       'PARAMETER["central_meridian",13.33333333333333],PARAMETER["false_easting",400000],PARAMETER["false_northing",400000],'
       'UNIT["Meter",1]]')
CELL, NX, NY = 10.0, 61, 21
X0, Y0 = 400000.0, 300000.0  # lower-left cell centre
SLOPE_END = 300.0


def height(x):
    t = np.tan(np.radians(30.0))
    return np.where(x < SLOPE_END, (SLOPE_END - x) * t, 0.0) + 1500.0


inputs = HERE / "Inputs"
shutil.rmtree(inputs, ignore_errors=True)  # pyshp would open existing files in place
for sub in ["REL", "RES", "ENT", "LINES"]:
    (inputs / sub).mkdir(parents=True, exist_ok=True)
x = np.arange(NX) * CELL
z = np.tile(height(x), (NY, 1))
with open(inputs / "DEM_sample.asc", "w") as f:
    f.write(f"ncols {NX}\nnrows {NY}\nxllcenter {X0}\nyllcenter {Y0}\ncellsize {CELL}\nNODATA_value -9999\n")
    for row in z:
        f.write(" ".join(f"{v:.3f}" for v in row) + "\n")
(inputs / "DEM_sample.prj").write_text(WKT)

mid = Y0 + (NY - 1) * CELL / 2
with shapefile.Writer(str(inputs / "REL" / "release1"), shapeType=shapefile.POLYGON) as w:
    w.field("name", "C", 20)
    w.field("thickness", "N", 10, 3)
    w.poly([[(X0 + 20, mid - 30), (X0 + 20, mid + 30), (X0 + 80, mid + 30), (X0 + 80, mid - 30), (X0 + 20, mid - 30)]])
    w.record("rel1", 1.0)
(inputs / "REL" / "release1.prj").write_text(WKT)

# A forest across the path where the slope meets the run-out, 80 m long.
with shapefile.Writer(str(inputs / "RES" / "forest1"), shapeType=shapefile.POLYGON) as w:
    w.field("name", "C", 20)
    w.poly([[(X0 + 260, mid - 60), (X0 + 260, mid + 60), (X0 + 340, mid + 60), (X0 + 340, mid - 60), (X0 + 260, mid - 60)]])
    w.record("forest")
(inputs / "RES" / "forest1.prj").write_text(WKT)

with shapefile.Writer(str(inputs / "LINES" / "path_aimec"), shapeType=shapefile.POLYLINE) as w:
    w.field("name", "C", 20)
    w.line([[(X0 + 10, mid), (X0 + 590, mid)]])
    w.record("path")
(inputs / "LINES" / "path_aimec.prj").write_text(WKT)
