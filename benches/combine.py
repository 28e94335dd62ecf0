#!/usr/bin/env python3
"""Joins the parts benches/gpu.sh measured into one JSON file and prints them as Markdown tables.

    combine.py WORK_DIR OUT_JSON
"""
import json
import pathlib
import re
import sys

work, out = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
# One file per law and size (benches/gpu.sh runs LAMMPS just before each size), in size order.
bed = {law: sorted((row for f in work.glob(f"bed_{law}_*.json") for row in json.loads(f.read_text())), key=lambda r: r["particles"]) for law in ("paper", "granular")}
other_step = {law: json.loads(f.read_text()) for law in ("paper", "granular") if (f := work / f"other_step_{law}.json").exists()}
lammps = []
lammps_file = work / "lammps.txt"
if lammps_file.exists():
    line = re.compile(r"LAMMPS (\S+), (\d+) atoms, (.+): ([0-9.]+) M particle-steps/s \(([0-9.]+) ms/step\)")
    for m in map(line.match, lammps_file.read_text().splitlines()):
        if m:
            lammps.append({"style": m[1], "atoms": int(m[2]), "how": m[3], "mparticle_steps_per_s": float(m[4]), "ms_per_step": float(m[5])})
scenes = {p.stem.removeprefix("scene_"): json.loads(p.read_text()) for p in sorted(work.glob("scene_*.json"))}
adapter = bed["paper"][0]["adapter"] if bed["paper"] else "?"
out.write_text(json.dumps({"adapter": adapter, "dense_bed": bed, "other_step": other_step, "lammps": lammps, "scenes": scenes}, indent=2))

STYLE = {"paper": "gran/hooke", "granular": "gran/hooke/history"}


def lammps_for(law, n):
    """The LAMMPS run of that law's style nearest in size (its bed rounds the count up)."""
    runs = [r for r in lammps if r["style"] == STYLE[law]]
    return min(runs, key=lambda r: abs(r["atoms"] - n)) if runs else None


def fmt(v, spec=".2f"):
    return "—" if v is None else format(v, spec)


staging = "staging its candidates" if bed["paper"] and bed["paper"][0].get("gpu_staging") else "not staging"
print(f"Adapter: {adapter}, the step {staging}. Million particle-steps per second; bytes per particle (B/p) and moved per particle-step (B/p-step) on the GPU.\n")
print("| particles | law | GPU | CPU | GPU/CPU | LAMMPS | CPU/LAMMPS | B/p (+ history) | B/p-step |")
print("|---|---|---|---|---|---|---|---|---|")
for law in ("paper", "granular"):
    for r in bed[law]:
        gpu = r["gpu"]["mparticle_steps_per_s"] if r.get("gpu") else None
        cpu = r["cpu"]["mparticle_steps_per_s"] if r.get("cpu") else None
        lmp = lammps_for(law, r["particles"])
        lmp_mps = lmp["mparticle_steps_per_s"] if lmp else None
        moved = r["gpu_bytes_per_particle_step"]
        memory = f'{r["gpu_bytes_per_particle"]:.0f}' + (f' (+{r["gpu_history_bytes_per_particle"]:.0f})' if r["gpu_history_bytes_per_particle"] else "")
        gpu_cell = "refused" if r.get("gpu_refused") else fmt(gpu)
        print(
            f'| {r["particles"]:,} | {law} | {gpu_cell} | {fmt(cpu)} | {fmt(gpu / cpu if gpu and cpu else None)} '
            f"| {fmt(lmp_mps)} | {fmt(cpu / lmp_mps if cpu and lmp_mps else None)} | {memory} | {moved:.0f} |"
        )
windows = []
for law in ("paper", "granular"):
    for r in bed[law]:
        w = lambda path: str(r[path]["window"]) if r.get(path) and "window" in r[path] else "—"
        windows.append(f'{r["particles"]:,} {law}: GPU {w("gpu")}, CPU {w("cpu")}')
print("\nSubsteps timed from the laid bed, after one untimed (at most 200, as LAMMPS runs): " + "; ".join(windows) + ".")
bindings = [
    f'{r["particles"]:,} {law}: {r["gpu_largest_binding"][0]}, {r["gpu_largest_binding"][1]:,} B'
    for law in ("paper", "granular")
    for r in bed[law]
    if "gpu_largest_binding" in r
]
if bindings:
    limit = next(r["gpu_max_binding"] for law in ("paper", "granular") for r in bed[law] if "gpu_max_binding" in r)
    print(f"\nThe largest GPU binding, against the device's {limit:,} B (`max_storage_buffer_binding_size`): " + "; ".join(bindings) + ".")
for law in ("paper", "granular"):
    for r in bed[law]:
        if r.get("gpu_refused"):
            print(f'\n{r["particles"]:,} particles, {law} law: the GPU path refused it: {r["gpu_refused"]}')
if other_step:
    print("\nThe GPU step staging its candidates in workgroup memory or not (million particle-steps per second):\n")
    print("| particles | law | staging | not staging | B/p-step staging | B/p-step not |")
    print("|---|---|---|---|---|---|")
    for law, rows in other_step.items():
        for o in rows:
            r = next((r for r in bed[law] if r["particles"] == o["particles"]), None)
            if r is None or not r.get("gpu") or not o.get("gpu"):
                continue
            staged, reads = (r, o) if r["gpu_staging"] else (o, r)
            print(
                f'| {o["particles"]:,} | {law} | {staged["gpu"]["mparticle_steps_per_s"]:.2f} | {reads["gpu"]["mparticle_steps_per_s"]:.2f} '
                f'| {staged["gpu_bytes_per_particle_step"]:.0f} | {reads["gpu_bytes_per_particle_step"]:.0f} |'
            )
print("\nFrames by pass (GPU ms from timestamp queries; the frame wall clock), averaged over the later half of the run:\n")
passes = ["simulation", "mesher", "surface", "sprites", "glitter"]
print("| scene | slots | " + " | ".join(passes) + " | Bevy's passes | frame | frame / simulation |")
print("|---|---|" + "---|" * (len(passes) + 3))
for name, s in scenes.items():
    gpu = {p: (s["passes"].get(p) or {}).get("gpu_ms") for p in passes}
    sim = gpu["simulation"]
    bevy = sum(s["bevy_passes_gpu_ms"].values()) if s["bevy_passes_gpu_ms"] else None
    frame = s["frame_ms"]
    cells = " | ".join(fmt(gpu[p], ".0f") for p in passes)
    name += f' (MSAA {s["msaa"]})' if "msaa" in s else ""
    print(f'| {name} | {s["slots"]:,} | {cells} | {fmt(bevy, ".0f")} | {fmt(frame, ".0f")} | {fmt(frame / sim if frame and sim else None)} |')
