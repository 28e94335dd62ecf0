"""AvaFrame's test avalanches on its generated topographies, for comparison with avalanche-run.

    python compare_avaframe.py reference [CASE ...]   generate the topography with AvaFrame's
                            own generator, write the release from our scenario file, run com1DFA:
                            avaframe/CASE/ with reference.json
    python compare_avaframe.py table CASE:DIR ...     our runs' outputs (avalanche-run --out DIR)
                            against the references, as a Markdown table

Needs the `avaframe` package (run.sh installs it in a virtual environment). Both models are
measured by the same code: the runout tip is the farthest point along the path whose peak flow
thickness reaches THRESHOLD_M, the travel angle alpha = atan(drop / path length) from the
release's highest point to the tip, the maximum speed the peak-speed grid's maximum.
"""

import json
import math
import pathlib
import re
import shutil
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
THRESHOLD_M = 0.1

# The generated topographies (AvaFrame's generateTopo options; everything else its defaults).
# `path` is the path coordinate s (m) of a point (x, y) of the grid.
CASES = {
    "parabola": {
        "scenario": "parabola.ron",
        "topo": {"demType": "PF", "xEnd": "5000", "yEnd": "2000", "channel": "False"},
        "dem": "Inputs/DEM_PF_Topo.asc",
    },
    "helix": {
        "scenario": "helix.ron",
        "topo": {"demType": "HX", "xEnd": "5000", "yEnd": "2000", "channel": "False"},
        "dem": "Inputs/DEM_HX_Topo.asc",
    },
}
# The helix's axis in the generated grid (its lower left sample is at (1000, -5000)) and radius
# (generateTopo's rHelix): the slope falls with the angle theta about the axis, from theta = 0
# west of it, turning through north (AvaFrame writes its rows south first).
HELIX_AXIS = (3500.0, -5000.0)
HELIX_RADIUS = 1250.0


def path_coordinate(case, x, y):
    """Distance along the avalanche path (m): x down the parabola; arc length on the helix."""
    if case == "parabola":
        return x
    theta = np.arctan2(-(y - HELIX_AXIS[1]), x - HELIX_AXIS[0]) + np.pi
    return theta * HELIX_RADIUS


def read_asc(path):
    """An ESRI ASCII grid: (header dict, rows north first)."""
    header = {}
    with open(path) as f:
        while True:
            pos = f.tell()
            parts = f.readline().split()
            if len(parts) == 2 and re.match(r"[a-zA-Z_]+$", parts[0]):
                header[parts[0].lower()] = float(parts[1]) if parts[1].lower() != "nan" else math.nan
            else:
                f.seek(pos)
                break
        data = np.loadtxt(f)
    nodata = header.get("nodata_value")
    if nodata is not None and not math.isnan(nodata):
        data[data == nodata] = np.nan
    return header, data


def cell_centres(header, shape):
    rows, cols = shape
    size = header["cellsize"]
    x0 = header["xllcenter"] if "xllcenter" in header else header["xllcorner"] + 0.5 * size
    y0 = header["yllcenter"] if "yllcenter" in header else header["yllcorner"] + 0.5 * size
    xs = x0 + size * np.arange(cols)
    ys = y0 + size * np.arange(rows)[::-1]
    return np.meshgrid(xs, ys)


def scenario_release(case):
    """The release polygon and depth of our scenario file (the one definition of both)."""
    text = (HERE / CASES[case]["scenario"]).read_text()
    polygon = re.search(r"polygon:\s*\[([^\]]*)\]", text).group(1)
    points = [(float(a), float(b)) for a, b in re.findall(r"\(\s*([-\d.]+)\s*,\s*([-\d.]+)\s*\)", polygon)]
    depth = float(re.search(r"depth:\s*([\d.]+)", text).group(1))
    return points, depth


def metrics(case, peak_thickness, peak_speed, dem):
    header, h = read_asc(peak_thickness)
    _, v = read_asc(peak_speed)
    dem_header, z = read_asc(dem)
    x, y = cell_centres(header, h.shape)
    s = path_coordinate(case, x, y)
    reached = np.nan_to_num(h) >= THRESHOLD_M
    tip = np.unravel_index(np.argmax(np.where(reached, s, -np.inf)), s.shape)
    points, _ = scenario_release(case)
    dx, dy = cell_centres(dem_header, z.shape)
    inside = points_in_polygon(dx, dy, points)
    top = np.unravel_index(np.argmax(np.where(inside, z, -np.inf)), z.shape)
    drop = z[top] - z[tip]
    length = s[tip] - path_coordinate(case, dx[top], dy[top])
    return {
        "travel_angle_deg": math.degrees(math.atan2(drop, length)),
        "runout_path_m": float(s[tip]),
        "max_speed_ms": float(np.nanmax(v)),
        "max_thickness_m": float(np.nanmax(h)),
    }


def points_in_polygon(x, y, polygon):
    inside = np.zeros(x.shape, dtype=bool)
    n = len(polygon)
    for i in range(n):
        (x1, y1), (x2, y2) = polygon[i], polygon[(i + 1) % n]
        crosses = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            at = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (x < at)
    return inside


def reference(case):
    import shapefile
    from avaframe.com1DFA import com1DFA
    from avaframe.in3Utils import cfgUtils, generateTopo, initializeProject

    ava = HERE / "avaframe" / case
    if ava.exists():
        shutil.rmtree(ava)
    initializeProject.initializeFolderStruct(str(ava), removeExisting=True)
    topo = cfgUtils.getModuleConfig(generateTopo, toPrint=False)
    for key, value in CASES[case]["topo"].items():
        topo["TOPO"][key] = value
    generateTopo.generateTopo(topo, ava)
    points, depth = scenario_release(case)
    writer = shapefile.Writer(str(ava / "Inputs" / "REL" / f"release_{case}"))
    writer.field("Name", "C", "40")
    writer.field("thickness", "N", decimal=4)
    writer.poly([points + [points[0]]])
    writer.record(case, depth)
    writer.close()
    main = cfgUtils.getGeneralConfig()
    main["MAIN"]["avalancheDir"] = str(ava)
    main["FLAGS"]["savePlot"] = "False"
    main["FLAGS"]["createReport"] = "False"
    cfg = cfgUtils.getModuleConfig(com1DFA, str(ava), toPrint=False)
    # samosAT with AvaFrame's standard (large avalanche) calibration, tan δ = 0.155.
    cfg["GENERAL"]["frictModel"] = "samosAT"
    started = time.perf_counter()
    com1DFA.com1DFAMain(main, cfgInfo=cfg)
    wall = time.perf_counter() - started
    peaks = ava / "Outputs" / "com1DFA" / "peakFiles"
    pft = next(peaks.glob("*_pft.asc"))
    pfv = next(peaks.glob("*_pfv.asc"))
    result = metrics(case, pft, pfv, ava / CASES[case]["dem"])
    mass = next((ava / "Outputs" / "com1DFA").glob("mass_*.txt")).read_text().splitlines()[1]
    result["released_mass_kg"] = float(mass.split(",")[1])
    result["com1dfa_wall_s"] = wall
    (ava / "reference.json").write_text(json.dumps(result, indent=2))
    print(case, result)


def table(runs):
    """One row per (case, output folder) and quantity: reference, ours, tolerance, verdict."""
    print("| case | run | quantity | com1DFA | ours | tolerance | |")
    print("|---|---|---|---|---|---|---|")
    for case, out in runs:
        out = pathlib.Path(out)
        ref = json.loads((HERE / "avaframe" / case / "reference.json").read_text())
        dem = HERE / "avaframe" / case / CASES[case]["dem"]
        ours = metrics(case, out / "peak_thickness.asc", out / "peak_speed.asc", dem)
        a, b = ref["travel_angle_deg"], ours["travel_angle_deg"]
        print(f"| {case} | {out.name} | travel angle α | {a:.1f}° | {b:.1f}° | ± 2° | {'pass' if abs(a - b) <= 2 else 'fail'} |")
        a, b = ref["max_speed_ms"], ours["max_speed_ms"]
        print(f"| {case} | {out.name} | maximum speed | {a:.1f} m/s | {b:.1f} m/s | ± 20 % | {'pass' if abs(a - b) <= 0.2 * a else 'fail'} |")
        a, b = ref["released_mass_kg"], json.loads((out / "summary.json").read_text())["mass_released_kg"]
        print(f"| {case} | {out.name} | released mass | {a / 1e6:.2f} kt | {b / 1e6:.2f} kt | ± 1 % | {'pass' if abs(a - b) <= 0.01 * a else 'fail'} |")
        a, b = ref["max_thickness_m"], ours["max_thickness_m"]
        print(f"| {case} | {out.name} | peak flow thickness | {a:.2f} m | {b:.2f} m | (shown) | |")
        wall = out / "process_wall_s"
        if "com1dfa_wall_s" in ref and wall.exists():
            a, b = ref["com1dfa_wall_s"], float(wall.read_text())
            print(f"| {case} | {out.name} | wall time, this machine | {a:.0f} s | {b:.0f} s | (shown) | |")


if __name__ == "__main__":
    if sys.argv[1:2] == ["reference"]:
        for case in sys.argv[2:] or list(CASES):
            reference(case)
    elif sys.argv[1:2] == ["table"]:
        table([arg.split(":", 1) for arg in sys.argv[2:]])
    else:
        sys.exit(__doc__)
