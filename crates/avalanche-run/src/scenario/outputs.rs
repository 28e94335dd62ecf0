//! Writes a run's outputs: `summary.json`, and each raster on the DEM's grid as `.asc` (with a
//! `.prj`) and GeoTIFF carrying the DEM's georeference, and as a colour-mapped PNG over a
//! hillshade of the terrain; optionally `snapshots.bin`.
//!
//! `snapshots.bin`, little-endian: the magic `AVSNAP01` (8 bytes), the particle count N (u32),
//! the frame count F (u32); then F frames, each the simulated time (f32, s), the substep (u64)
//! and N particles of 32 bytes: position x, y, z (f32, m), radius (f32, m; ≤ 0 once removed),
//! velocity x, y, z (f32, m/s), inverse mass (f32, 1/kg).

use std::path::Path;

use super::file::ScenarioError;
use super::load::LoadedScenario;
use super::maps::map_image;
use super::run::RunResult;
use crate::gis::raster::{Formats, write_raster};

/// A result raster: its file name, title and unit, whether the scenario asks for it, its values.
pub struct Raster<'a> {
    pub name: &'static str,
    pub title: &'static str,
    pub unit: &'static str,
    pub on: bool,
    pub values: &'a [f32],
}

/// The result rasters a run writes.
pub fn rasters<'a>(l: &LoadedScenario, result: &'a RunResult) -> [Raster<'a>; 5] {
    let o = &l.scenario.outputs;
    [
        Raster { name: "deposit", title: "deposit thickness", unit: "m", on: o.deposit, values: &result.deposit },
        Raster { name: "peak_speed", title: "peak flow velocity", unit: "m/s", on: o.peak_speed, values: &result.peak_speed },
        Raster { name: "peak_thickness", title: "peak flow thickness", unit: "m", on: o.peak_thickness, values: &result.peak_thickness },
        Raster { name: "peak_pressure", title: "peak pressure", unit: "kPa", on: o.peak_pressure, values: &result.peak_pressure },
        Raster { name: "peak_travel_angle", title: "peak travel angle", unit: "deg", on: o.travel_angle, values: &result.peak_travel_angle },
    ]
}

/// Writes everything into `dir` (created if missing).
pub fn write_outputs(dir: &Path, l: &LoadedScenario, result: &RunResult) -> Result<(), ScenarioError> {
    let io = |what: &str, e: &dyn std::fmt::Display| ScenarioError::new(dir, format!("writing {what}: {e}"));
    std::fs::create_dir_all(dir).map_err(|e| io("the output folder", &e))?;
    let json = serde_json::to_string_pretty(&result.summary).map_err(|e| io("summary.json", &e))?;
    crate::atomic::write(&dir.join("summary.json"), json).map_err(|e| io("summary.json", &e))?;
    let formats = Formats { asc: l.scenario.outputs.asc, geotiff: l.scenario.outputs.geotiff };
    for r in rasters(l, result).iter().filter(|r| r.on) {
        write_raster(dir, r.name, &l.georef, r.values, formats).map_err(|e| io(r.name, &e))?;
        crate::atomic::write_png(&dir.join(format!("{}.png", r.name)), &map_image(&l.map, r.values, r.title, r.unit)).map_err(|e| io(r.name, &e))?;
    }
    for (t, thickness, speed) in &result.time_steps {
        for (name, title, unit, values) in [("thickness", "flow thickness", "m", thickness), ("speed", "flow velocity", "m/s", speed)] {
            let name = format!("{name}_t{t:.2}");
            write_raster(dir, &name, &l.georef, values, formats).map_err(|e| io(&name, &e))?;
            crate::atomic::write_png(&dir.join(format!("{name}.png")), &map_image(&l.map, values, &format!("{title} at {t:.2} s"), unit))
                .map_err(|e| io(&name, &e))?;
        }
    }
    if let Some(t) = &result.thalweg {
        let mut csv = String::from("s_m,z_m,cross_section_peak\n");
        for (s, z, peak) in &t.profile {
            csv += &format!("{s},{},{peak}\n", *z as f64 + l.elevation_origin);
        }
        crate::atomic::write(&dir.join("profile.csv"), csv).map_err(|e| io("profile.csv", &e))?;
        crate::atomic::write_png(&dir.join("profile.png"), &super::maps::profile_image(t, l.elevation_origin)).map_err(|e| io("profile.png", &e))?;
    }
    crate::atomic::write(&dir.join("report.md"), report(l, result)).map_err(|e| io("report.md", &e))?;
    if !result.snapshots.is_empty() {
        crate::atomic::write(&dir.join("snapshots.bin"), snapshot_bytes(&result.snapshots)).map_err(|e| io("snapshots.bin", &e))?;
    }
    Ok(())
}

/// The `snapshots.bin` layout described above.
pub fn snapshot_bytes(frames: &[(f32, u64, Vec<bevy_avalanche::sim::layout::Particle>)]) -> Vec<u8> {
    let n = frames.first().map_or(0, |f| f.2.len());
    let mut out = b"AVSNAP01".to_vec();
    out.extend((n as u32).to_le_bytes());
    out.extend((frames.len() as u32).to_le_bytes());
    for (t, step, particles) in frames {
        out.extend(t.to_le_bytes());
        out.extend(step.to_le_bytes());
        for p in particles {
            for v in p.pos_radius.to_array().into_iter().chain(p.vel_inv_mass.to_array()) {
                out.extend(v.to_le_bytes());
            }
        }
    }
    out
}

/// A Markdown report of a run: its inputs, figures and runout, beside the rasters.
pub fn report(l: &LoadedScenario, result: &RunResult) -> String {
    use std::fmt::Write;
    let s = &result.summary;
    let p = &s.parameters;
    let mut out = String::new();
    let _ = writeln!(out, "# Avalanche run: {}\n", s.scenario);
    // (The wall time is in summary.json: a repeated run writes this report unchanged.)
    let _ = writeln!(out, "avalanche-run {}, {:?} backend on {}.\n", s.version, s.backend, s.adapter);
    let _ = writeln!(out, "## Inputs\n");
    let _ = writeln!(out, "| | |\n|---|---|");
    let h = &l.georef.header;
    let _ = writeln!(out, "| terrain | {} × {} cells of {} m, CRS {} |", h.ncols, h.nrows, h.cellsize, l.georef.crs.name());
    let _ = writeln!(
        out,
        "| released | {} particles of radius {} m, {:.0} kg ({:.0} m³ at {:.0} kg/m³) |",
        s.particles_released,
        p.particle_radius_m,
        s.mass_released_kg,
        s.mass_released_kg / p.snow_density as f64,
        p.snow_density
    );
    let _ = writeln!(
        out,
        "| terrain friction | {:?}, μ {}, ξ {} m/s², earth pressure k {} |",
        p.terrain.friction_law, p.terrain.coulomb_mu, p.terrain.voellmy_xi, p.terrain.earth_pressure
    );
    let _ = writeln!(out, "| contacts | {:?} |", p.dem.model);
    let forest = l.resistance.iter().filter(|&&c| c > 0.0).count();
    if forest > 0 {
        let c = l.resistance.iter().copied().fold(0.0, f32::max);
        let _ = writeln!(out, "| resistance areas | {forest} terrain cells, c_res up to {c} |");
    }
    let _ = writeln!(out, "| substep | {} s, {} substeps; peaks every {:.3} s |\n", p.dt_s, p.substeps, p.peak_interval_s);
    let _ = writeln!(out, "## Results\n");
    let _ = writeln!(out, "| | |\n|---|---|");
    let _ = writeln!(out, "| simulated | {:.2} s ({}) |", s.simulated_time_s, s.stop_reason);
    let _ = writeln!(
        out,
        "| deposited | {:.0} kg; still moving {:.0} kg; left the terrain {:.0} kg |",
        s.mass_deposited_kg, s.mass_still_moving_kg, s.mass_removed_kg
    );
    let _ = writeln!(out, "| maximum speed | {:.1} m/s |", s.max_speed_m_s);
    let _ = writeln!(out, "| peak flow thickness | {:.2} m |", s.max_flow_thickness_m);
    let _ = writeln!(out, "| peak pressure | {:.1} kPa |\n", s.max_pressure_kpa);
    let _ = writeln!(out, "## Runout\n");
    if let Some(t) = &s.thalweg_runout {
        let unit = match t.measure {
            super::file::RunoutMeasure::Pressure => "kPa",
            super::file::RunoutMeasure::Thickness => "m",
        };
        let _ = writeln!(out, "Along the path ({:.0} m), where the cross-section's peak {:?} exceeds {} {unit}:\n", t.path_length_m, t.measure, t.threshold);
        let _ = writeln!(out, "| | |\n|---|---|");
        let _ = writeln!(out, "| release (first above threshold) | s = {:.1} m, z = {:.1} m |", t.release_s_m, t.release_z_m as f64 + s.elevation_origin_m);
        let _ = writeln!(
            out,
            "| runout point | s = {:.1} m, z = {:.1} m, at ({:.1}, {:.1}) |",
            t.runout_s_m,
            t.runout_z_m as f64 + s.elevation_origin_m,
            t.runout_point[0],
            t.runout_point[1]
        );
        let _ = writeln!(out, "| drop | {:.1} m |", t.drop_m);
        let _ = writeln!(out, "| travel angle α | {:.2}° |", t.travel_angle_deg);
        if let Some(ab) = &t.alpha_beta {
            let reach = ab.runout_s_m.map_or("beyond the path".to_string(), |s| format!("s = {s:.1} m"));
            let _ =
                writeln!(out, "| α–β model | β {:.2}° (β point s = {:.1} m), α {:.2}° ± 2.3°, runout {reach} |", ab.beta_deg, ab.beta_point_s_m, ab.alpha_deg);
        }
        let _ = writeln!(out, "\n![The path's profile, with the energy lines](profile.png)\n\nThe profile (s, z, cross-section peak) is in `profile.csv`.");
    } else if let Some(r) = &s.fall_line_runout {
        let _ = writeln!(
            out,
            "No path given: along the fall line from the highest release point to the farthest deposited particle, {:.1} m, drop {:.1} m, travel angle {:.2}°.",
            r.distance_m, r.drop_m, r.travel_angle_deg
        );
    } else {
        let _ = writeln!(out, "Nothing deposited.");
    }
    if !s.warnings.is_empty() {
        let _ = writeln!(out, "\n## Warnings\n");
        for w in &s.warnings {
            let _ = writeln!(out, "- {w}");
        }
    }
    out
}
