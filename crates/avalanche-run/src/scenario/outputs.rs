//! Writes a run's outputs: `summary.json`, and each grid as `.asc` (for GIS tools) and as a
//! colour-mapped PNG over a hillshade of the terrain, and optionally `snapshots.bin`.
//!
//! `snapshots.bin`, little-endian: the magic `AVSNAP01` (8 bytes), the particle count N (u32),
//! the frame count F (u32); then F frames, each the simulated time (f32, s), the substep (u64)
//! and N particles of 32 bytes: position x, y, z (f32, m), radius (f32, m; ≤ 0 once removed),
//! velocity x, y, z (f32, m/s), inverse mass (f32, 1/kg).

use std::path::Path;

use bevy::math::Vec3;

use super::file::ScenarioError;
use super::load::LoadedScenario;
use super::run::RunResult;
use bevy_avalanche::terrain::Heightmap;
use bevy_avalanche::terrain::asc::write_asc;

/// Lambertian shade of each sample, lit from the north-west at 45° (0 where there is no data; a
/// sample beside a hole is shaded as flat towards it).
pub fn hillshade(map: &Heightmap) -> Vec<f32> {
    let light = Vec3::new(-1.0, 1.4, -1.0).normalize();
    let (w, d) = (map.width as i64, map.depth as i64);
    let raw = |x: i64, z: i64| map.sample(x.clamp(0, w - 1) as u32, z.clamp(0, d - 1) as u32);
    (0..w * d)
        .map(|i| {
            let (x, z) = (i % w, i / w);
            let centre = raw(x, z);
            if centre.is_nan() {
                return 0.0; // no data: black
            }
            let h = |x, z| Some(raw(x, z)).filter(|v| !v.is_nan()).unwrap_or(centre);
            let dx = (h(x + 1, z) - h(x - 1, z)) / (2.0 * map.cell_size);
            let dz = (h(x, z + 1) - h(x, z - 1)) / (2.0 * map.cell_size);
            Vec3::new(-dx, 1.0, -dz).normalize().dot(light).clamp(0.1, 1.0)
        })
        .collect()
}

/// Blue → cyan → yellow → red for t in 0..1.
fn ramp(t: f32) -> [f32; 3] {
    let stops = [[0.1, 0.2, 0.9], [0.0, 0.8, 0.9], [1.0, 0.9, 0.1], [0.9, 0.1, 0.1]];
    let x = t.clamp(0.0, 1.0) * 3.0;
    let (i, f) = ((x as usize).min(2), x - (x as usize).min(2) as f32);
    std::array::from_fn(|k| stops[i][k] + (stops[i + 1][k] - stops[i][k]) * f)
}

/// The grid over the hillshade: grey where the value is zero, coloured by value / max elsewhere.
pub fn map_image(map: &Heightmap, values: &[f32]) -> image::RgbImage {
    let shade = hillshade(map);
    let max = values.iter().copied().fold(0.0f32, f32::max).max(1e-6);
    image::RgbImage::from_fn(map.width, map.depth, |x, z| {
        let i = (z * map.width + x) as usize;
        let s = shade[i];
        let c = if values[i] > 0.0 { ramp(values[i] / max).map(|c| 0.35 * s + 0.65 * c) } else { [s * 0.9; 3] };
        image::Rgb(c.map(|v| (v.clamp(0.0, 1.0) * 255.0) as u8))
    })
}

/// Writes everything into `dir` (created if missing).
pub fn write_outputs(dir: &Path, l: &LoadedScenario, result: &RunResult) -> Result<(), ScenarioError> {
    let io = |what: &str, e: &dyn std::fmt::Display| ScenarioError::new(dir, format!("writing {what}: {e}"));
    std::fs::create_dir_all(dir).map_err(|e| io("the output folder", &e))?;
    let json = serde_json::to_string_pretty(&result.summary).map_err(|e| io("summary.json", &e))?;
    std::fs::write(dir.join("summary.json"), json).map_err(|e| io("summary.json", &e))?;
    let outputs = &l.scenario.outputs;
    for (on, name, grid) in [
        (outputs.deposit, "deposit", &result.deposit),
        (outputs.peak_speed, "peak_speed", &result.peak_speed),
        (outputs.peak_thickness, "peak_thickness", &result.peak_thickness),
    ] {
        if !on {
            continue;
        }
        std::fs::write(dir.join(format!("{name}.asc")), write_asc(&l.header, grid)).map_err(|e| io(name, &e))?;
        map_image(&l.map, grid).save(dir.join(format!("{name}.png"))).map_err(|e| io(name, &e))?;
    }
    if !result.snapshots.is_empty() {
        std::fs::write(dir.join("snapshots.bin"), snapshot_bytes(&result.snapshots)).map_err(|e| io("snapshots.bin", &e))?;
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
