//! Scenario files, the runner on both paths, and the analytic incline.

use std::path::Path;
use std::sync::Arc;

use avalanche_run::scenario::{Backend, LoadedScenario, Progress, RunOptions, Scenario, run, write_outputs};
use bevy_avalanche::params::DemParams;
use bevy_avalanche::terrain::asc::parse_asc;

const SAMPLE: &str = "assets/scenarios/incline.ron";

fn sample() -> Scenario {
    Scenario::read(Path::new(SAMPLE)).expect("the sample parses")
}

fn load(s: Scenario) -> Result<LoadedScenario, String> {
    LoadedScenario::from_scenario(s, Path::new(SAMPLE)).map_err(|e| e.to_string())
}

fn opts(backend: Backend) -> RunOptions {
    RunOptions { backend, progress: Progress::Quiet, stop: Arc::default(), checkpoints: None }
}

#[test]
fn bad_scenarios_name_the_file_and_field() {
    let text = std::fs::read_to_string(SAMPLE).unwrap();
    let err = Scenario::parse(&text.replace("particle_radius", "particle_radios"), Path::new("x.ron")).unwrap_err().to_string();
    assert!(err.starts_with("x.ron:") && err.contains("particle_radios"), "{err}");
    let mut s = sample();
    s.releases[0].polygon[1] = (500.0, 9.0);
    let err = load(s).unwrap_err();
    assert!(err.contains("releases[0].polygon") && err.contains("outside the terrain"), "{err}");
    let mut s = sample();
    s.releases[0].depth = Some(0.0);
    assert!(load(s).unwrap_err().contains("releases[0].depth"));
    let mut s = sample();
    s.stop_speed = Some(-0.1);
    assert!(load(s).unwrap_err().contains("stop_speed"));
    let mut s = sample();
    s.stop_energy = 1.5;
    assert!(load(s).unwrap_err().contains("stop_energy"));
    let mut s = sample();
    s.duration = -1.0;
    assert!(load(s).unwrap_err().contains("duration"));
    let mut s = sample();
    s.friction = Some(avalanche_run::scenario::file::FrictionSpec::Coulomb { mu: f32::NAN });
    assert!(load(s).unwrap_err().contains("friction"));
    for k in [-0.5, f32::NAN, 11.0] {
        let mut s = sample();
        s.earth_pressure = Some(k);
        let err = load(s).unwrap_err();
        assert!(err.contains("earth_pressure") && err.contains("0..=10"), "{err}");
    }
    let mut s = sample();
    s.earth_pressure = Some(1.0);
    assert_eq!(load(s).unwrap().params.terrain.earth_pressure, 1.0);
    for k in [0.0, -2.0e4, f32::INFINITY, 1e9] {
        let mut s = sample();
        s.contact_spring = Some(k);
        let err = load(s).unwrap_err();
        assert!(err.contains("contact_spring") && err.contains("N/m"), "{err}");
    }
    let mut s = sample();
    s.contact_spring = Some(2.0e4);
    let preset = load(sample()).unwrap().params.dem;
    assert_eq!(load(s).unwrap().params.dem, DemParams { spring: 2.0e4, ..preset }, "only the spring changes");
    let mut s = sample();
    s.terrain = Some(avalanche_run::scenario::file::TerrainSpec::Asc { path: "missing.asc".into() });
    let err = load(s).unwrap_err();
    assert!(err.contains("terrain.path") && err.contains("missing.asc"), "{err}");
}

#[test]
fn incline_runout_matches_the_coulomb_block() {
    // Stop at rest (the block's analytic runout), not at 1 % of the peak energy.
    let l = load(Scenario { stop_energy: 1e-6, ..sample() }).unwrap();
    let r = run(&l, &opts(Backend::Cpu)).unwrap();
    let s = &r.summary;
    // Mass balance, exactly, by count and by mass.
    assert_eq!(s.deposited + s.moving + s.removed_outside + s.removed_non_finite, s.particles_released);
    let mass = s.mass_deposited_kg + s.mass_moving_kg + s.mass_removed_kg;
    assert!((mass - s.mass_released_kg).abs() < 1e-6 * s.mass_released_kg);
    // It stops by the energy rule, once the energy fell below 1 % of a peak reached on the way.
    let stop = s.stop_time_s.unwrap_or_else(|| panic!("it comes to rest: {}", s.stop_reason));
    let last = s.time_series.last().unwrap();
    assert!(last.kinetic_energy_j < 0.01 * s.peak_kinetic_energy_j && s.peak_time_s > 1.0 && stop > s.peak_time_s + 1.0);
    // Accelerates at g(sin θ − μ cos θ) on the 22° incline.
    let (theta, mu) = (22f32.to_radians(), 0.35f32);
    let expected = 9.81 * (theta.sin() - mu * theta.cos());
    let pts: Vec<(f32, f32)> = s.time_series.iter().filter(|p| (1.0..6.0).contains(&p.t)).map(|p| (p.t, p.centroid[0] / theta.cos())).collect();
    let a = quadratic_coefficient(&pts) * 2.0;
    assert!((a - expected).abs() < 0.05 * expected, "acceleration {a} vs {expected}");
    // Travel angle within 1.5° of the friction angle.
    let runout = s.fall_line_runout.as_ref().unwrap();
    assert!((runout.travel_angle_deg - mu.atan().to_degrees()).abs() < 1.5, "α = {}°", runout.travel_angle_deg);
    // The peak travel angle where the farthest particle stopped: it arrived there with little
    // speed left, so its energy line's angle is the friction angle (Δz = μ·s).
    let far = r.particles.iter().filter(|p| p.is_alive()).max_by(|a, b| a.position().x.total_cmp(&b.position().x)).unwrap().position();
    let cell = ((far.z / l.map.cell_size).round() as u32 * l.map.width + (far.x / l.map.cell_size).round() as u32) as usize;
    let gamma = r.peak_travel_angle[cell];
    assert!((gamma - mu.atan().to_degrees()).abs() < 2.0, "peak travel angle {gamma}° at the tip, atan μ = {}°", mu.atan().to_degrees());
    // Deposit depth integrates to the settled volume.
    // (The deposit raster is slope-normal: over each cell's horizontal area it stands thickness / cos θ.)
    let cos = avalanche_run::scenario::rasters::RasterGrid::new(&l.map, &l.planes).cos_slope;
    let volume: f32 = r.deposit.iter().zip(&cos).map(|(d, c)| d / c).sum::<f32>() * l.map.cell_size * l.map.cell_size;
    assert!((volume - (s.mass_deposited_kg / 300.0) as f32).abs() < 1e-3 * volume, "deposit {volume} m³ vs the settled mass's volume");
}

/// Least-squares c2 of y = c0 + c1·t + c2·t².
fn quadratic_coefficient(pts: &[(f32, f32)]) -> f32 {
    let n = pts.len() as f64;
    let s = |f: &dyn Fn(f64, f64) -> f64| pts.iter().map(|&(t, y)| f(t as f64, y as f64)).sum::<f64>();
    let (s1, s2, s3, s4) = (s(&|t, _| t), s(&|t, _| t * t), s(&|t, _| t * t * t), s(&|t, _| t.powi(4)));
    let (y0, y1, y2) = (s(&|_, y| y), s(&|t, y| t * y), s(&|t, y| t * t * y));
    let m = [[n, s1, s2], [s1, s2, s3], [s2, s3, s4]];
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let mut m2 = m;
    for (row, y) in m2.iter_mut().zip([y0, y1, y2]) {
        row[2] = y;
    }
    (det(m2) / det(m)) as f32
}

#[test]
fn sample_runs_on_both_paths_and_they_agree() {
    let mut s = sample();
    s.duration = 2.0;
    s.stop_energy = 0.0;
    s.outputs.snapshots_every = Some(100);
    let l = load(s).unwrap();
    let cpu = run(&l, &opts(Backend::Cpu)).unwrap().summary;
    let gpu = run(&l, &opts(Backend::Gpu)).unwrap();
    let g = &gpu.summary;
    assert_eq!((g.particles_released, g.in_domain, g.removed_outside), (cpu.particles_released, cpu.in_domain, cpu.removed_outside));
    assert_eq!(g.time_series.len(), cpu.time_series.len());
    let (a, b) = (g.time_series.last().unwrap(), cpu.time_series.last().unwrap());
    let d: f32 = (0..3).map(|k| (a.centroid[k] - b.centroid[k]).powi(2)).sum::<f32>().sqrt();
    assert!(d < 0.01, "centroids {:?} vs {:?}", a.centroid, b.centroid);
    assert!((a.kinetic_energy_j - b.kinetic_energy_j).abs() < 0.01 * b.kinetic_energy_j, "{} vs {} J", a.kinetic_energy_j, b.kinetic_energy_j);

    // The outputs: summary and grids that GIS tools (and our reader) open.
    let dir = std::env::temp_dir().join(format!("avalanche_out_{}", std::process::id()));
    write_outputs(&dir, &l, &gpu).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["particles_released"], g.particles_released);
    for (name, grid) in [("deposit", &gpu.deposit), ("peak_speed", &gpu.peak_speed), ("peak_thickness", &gpu.peak_thickness)] {
        let (_, back) = parse_asc(&std::fs::read_to_string(dir.join(format!("{name}.asc"))).unwrap()).unwrap();
        assert_eq!(&back.heights, grid, "{name}.asc round trip");
        // The map: k × k pixels a cell above a 64 px legend; the largest value in viridis' yellow.
        let png = image::open(dir.join(format!("{name}.png"))).unwrap().to_rgb8();
        let k = (png.height() - 64) / l.map.depth;
        assert!(k >= 1 && png.height() == l.map.depth * k + 64 && png.width() >= (l.map.width * k).max(520), "{name}.png");
        let top = (0..grid.len()).max_by(|&a, &b| grid[a].total_cmp(&grid[b])).unwrap();
        let (x, z) = (top as u32 % l.map.width, top as u32 / l.map.width);
        let [r, _, b] = png.get_pixel(x * k + k / 2, z * k + k / 2).0;
        assert!(grid[top] <= 0.0 || (r > 150 && b < 120), "{name}.png at its maximum: {:?}", (r, b));
    }
    assert!(gpu.peak_speed.iter().any(|&v| v > 0.5), "the peak-speed map records the motion");
    let bin = std::fs::read(dir.join("snapshots.bin")).unwrap();
    let (n, frames) = (u32::from_le_bytes(bin[8..12].try_into().unwrap()) as usize, u32::from_le_bytes(bin[12..16].try_into().unwrap()) as usize);
    assert_eq!(&bin[..8], b"AVSNAP01");
    assert_eq!((n, frames), (24, gpu.snapshots.len()));
    assert!(frames >= 5, "every 100 substeps over 2 s");
    assert_eq!(bin.len(), 16 + frames * (12 + 32 * n));
    let step1 = u64::from_le_bytes(bin[16 + 12 + 32 * n + 4..16 + 12 + 32 * n + 12].try_into().unwrap());
    assert_eq!(step1, 100);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_thin_release_of_coarse_particles_balances_mass_and_volume() {
    let mut s = sample();
    // A slab 0.5 m thick (normal to the 22° slope) over the 4 m × 6 m polygon, resolved by
    // particles 1 m across: V = 0.5 m × 24 m² / cos 22° (the slope's true area).
    s.releases[0].depth = Some(0.5);
    s.stop_energy = 0.0;
    s.duration = 0.2;
    s.stop_speed = Some(100.0);
    let l = load(s).unwrap();
    let mass: f64 = l.particles.iter().map(|p| p.mass() as f64).sum();
    let released = 12.0 / 22f64.to_radians().cos();
    let expected = 300.0 * released;
    assert!((mass - expected).abs() < 1e-5 * expected, "released mass {mass} kg is ρ·V = {expected} kg");
    assert!(l.particles.len() >= 24 && l.particles.iter().all(|p| p.radius() == 0.5), "one layer of 1 m particles");
    // The deposit gives the released volume back.
    let r = run(&l, &opts(Backend::Cpu)).unwrap();
    let cos = avalanche_run::scenario::rasters::RasterGrid::new(&l.map, &l.planes).cos_slope;
    let volume: f64 = r.deposit.iter().zip(&cos).map(|(&d, &c)| (d / c) as f64).sum::<f64>() * (l.map.cell_size * l.map.cell_size) as f64;
    assert!((volume - released).abs() < 1e-4 * released, "deposit {volume} m³ vs released {released} m³");
    // The peak flow thickness is the slab's, where it lay.
    let slab = 0.5;
    assert!((r.summary.max_flow_thickness_m - slab).abs() < 0.05 * slab, "peak thickness {} m, slab {slab} m", r.summary.max_flow_thickness_m);
}

#[test]
fn a_release_partly_off_the_terrain_carries_the_mass_of_the_part_on_it() {
    use bevy::math::Vec2;
    use bevy_avalanche::sim::spawn::{ReleaseShape, ReleaseZone, release_particles};
    let planes = bevy_avalanche::terrain::TerrainPlanes::from_heightmap(&bevy_avalanche::terrain::Heightmap::flat(32, 1.0, 0.0), 1);
    // A 10 m × 8 m rectangle and a triangle, each half over the 32 m × 32 m terrain.
    let rect = ReleaseZone::rect(Vec2::new(32.0, 10.0), Vec2::new(5.0, 4.0), 1.0);
    let triangle = ReleaseZone { shape: ReleaseShape::Polygon(vec![Vec2::new(28.0, 2.0), Vec2::new(36.0, 2.0), Vec2::new(28.0, 10.0)]), ..rect.clone() };
    // On the terrain: 5 m × 8 m of the rectangle; of the triangle, the 4 m wide strip x 28..32
    // (8·8/2 minus the 4·4/2 corner beyond x = 32).
    for (zone, area) in [(rect, 40.0f64), (triangle, 32.0 - 8.0)] {
        let ps = release_particles(&zone, &planes, 0.5, u64::MAX).unwrap();
        let mass: f64 = ps.iter().map(|p| p.mass() as f64).sum();
        let expected = 300.0 * area * 1.0;
        assert!((mass - expected).abs() < 1e-5 * expected, "{:?}: {mass} kg, ρ·A·D = {expected} kg", zone.shape);
        assert!(ps.iter().all(|p| p.position().x < 32.0), "only the part over the terrain releases");
    }
}

#[test]
fn below_the_friction_angle_the_block_stays_put() {
    let mut s = sample();
    s.runout.path.clear(); // the sample's path lies on its own incline
    s.terrain = Some(avalanche_run::scenario::file::TerrainSpec::Incline {
        angle_deg: 15.0,
        length: 60.0,
        runout_angle_deg: 15.0,
        runout: 10.0,
        width: 24.0,
        cell_size: 1.0,
    });
    s.duration = 4.0;
    s.stop_energy = 0.0;
    let l = load(s).unwrap();
    let r = run(&l, &opts(Backend::Cpu)).unwrap();
    let (first, last) = (&r.summary.time_series[0], r.summary.time_series.last().unwrap());
    let moved = (last.centroid[0] - first.centroid[0]).abs();
    assert!(moved < 0.02, "tan 15° < 0.35: moved {moved} m");
}

#[test]
fn a_block_below_its_friction_angle_stays_put_at_any_elevation() {
    use bevy_avalanche::terrain::asc::{AscHeader, write_asc};
    let dir = std::env::temp_dir().join(format!("avalanche_elevation_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (base, easting, northing) in [(0.0, 0.0, 0.0), (5000.0, 1.0e6, 5.2e6)] {
        // A 15° incline falling to the east, 60 m × 24 m, as a georeferenced grid.
        let (w, d) = (61u32, 25u32);
        let header = AscHeader { ncols: w, nrows: d, lower_left_center: bevy::math::DVec2::new(easting, northing), cellsize: 1.0, nodata: None };
        let heights: Vec<f32> = (0..w * d).map(|i| base + (60 - i % w) as f32 * 15f32.to_radians().tan()).collect();
        std::fs::write(dir.join("dem.asc"), write_asc(&header, &heights)).unwrap();
        let mut s = sample();
        s.terrain = Some(avalanche_run::scenario::file::TerrainSpec::Asc { path: "dem.asc".into() });

        s.runout.path.clear(); // the sample's path lies on its own incline
        let (x, y) = (easting + 20.0, northing + 8.0);
        s.releases[0].polygon = vec![(x, y), (x + 4.0, y), (x + 4.0, y + 6.0), (x, y + 6.0)];
        s.duration = 20.0;
        s.stop_energy = 0.0;
        let l = LoadedScenario::from_scenario(s, &dir.join("scenario.ron")).unwrap();
        assert_eq!(l.elevation_origin, base as f64, "heights are taken relative to the lowest sample");
        for backend in [Backend::Cpu, Backend::Gpu] {
            let r = run(&l, &opts(backend)).unwrap();
            let series = &r.summary.time_series;
            let at = |t: f32| series.iter().find(|p| p.t >= t).unwrap().centroid;
            let (a, b) = (at(1.0), series.last().unwrap().centroid);
            let drift = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>().sqrt();
            assert!(drift < 1e-3, "{backend:?} at {base} m: drift {drift} m over 19 s (tan 15° < μ 0.35)");
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_dem_clipped_with_nodata_loads_and_snow_leaving_it_is_removed_and_counted() {
    use bevy_avalanche::terrain::asc::{AscHeader, write_asc};
    let dir = std::env::temp_dir().join(format!("avalanche_nodata_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A 30° incline falling to the east, clipped: NODATA beyond column 40 and in the two
    // northernmost and southernmost rows, as a DEM cut to its area of interest is delivered.
    let (w, d) = (61u32, 25u32);
    let header = AscHeader { ncols: w, nrows: d, lower_left_center: bevy::math::DVec2::new(500.0, 800.0), cellsize: 1.0, nodata: Some(-9999.0) };
    let heights: Vec<f32> = (0..w * d)
        .map(|i| {
            let (col, row) = (i % w, i / w);
            if col > 40 || row < 2 || row > d - 3 { -9999.0 } else { 900.0 + (60 - col) as f32 * 30f32.to_radians().tan() }
        })
        .collect();
    std::fs::write(dir.join("dem.asc"), write_asc(&header, &heights)).unwrap();
    let mut s = sample();
    s.terrain = Some(avalanche_run::scenario::file::TerrainSpec::Asc { path: "dem.asc".into() });

    s.runout.path.clear(); // the sample's path lies on its own incline
    s.releases[0].polygon = vec![(505.0, 808.0), (515.0, 808.0), (515.0, 816.0), (505.0, 816.0)];
    s.friction = Some(avalanche_run::scenario::file::FrictionSpec::Coulomb { mu: 0.2 });
    s.duration = 6.0;
    s.stop_energy = 0.0;
    let l = LoadedScenario::from_scenario(s, &dir.join("scenario.ron")).unwrap();
    assert!(l.map.is_hole(50, 10) && !l.map.is_hole(10, 10));
    let n = l.particles.len() as u32;
    let mut removed = Vec::new();
    for backend in [Backend::Cpu, Backend::Gpu] {
        let r = run(&l, &opts(backend)).unwrap();
        let s = &r.summary;
        assert!(s.removed_outside > n / 2, "{backend:?}: most of the {n} particles slid into the hole: {} removed", s.removed_outside);
        assert!(r.particles.iter().filter(|p| p.is_alive()).all(|p| l.planes.contains(p.position().x, p.position().z)), "none left over the hole");
        assert_eq!(s.deposited + s.moving + s.removed_outside + s.removed_non_finite, n, "every particle is accounted for");
        // Every raster has no data over the hole.
        for (i, _) in l.map.heights.iter().enumerate().filter(|(_, h)| h.is_nan()) {
            let values = [r.deposit[i], r.peak_speed[i], r.peak_thickness[i], r.peak_pressure[i], r.peak_travel_angle[i]];
            assert!(values.iter().all(|v| v.is_nan()), "{backend:?}: NODATA at sample {i}: {values:?}");
        }
        removed.push(s.removed_outside);
    }
    assert_eq!(removed[0], removed[1], "CPU and GPU remove the same particles");
    // The terrain mesh has no triangle over a hole.
    let mesh = bevy_avalanche::terrain::mesh::terrain_mesh(&l.map);
    let positions = mesh.attribute(bevy::mesh::Mesh::ATTRIBUTE_POSITION).unwrap().as_float3().unwrap();
    let Some(bevy::mesh::Indices::U32(indices)) = mesh.indices() else { panic!("u32 indices") };
    assert!(positions.iter().all(|p| p.iter().all(|v| v.is_finite())), "finite bounds");
    let over_hole = indices.chunks(3).filter(|t| {
        let c = t.iter().map(|&i| bevy::math::Vec3::from_array(positions[i as usize])).sum::<bevy::math::Vec3>() / 3.0;
        !l.planes.contains(c.x, c.z)
    });
    assert_eq!(over_hole.count(), 0, "the mesh shows the hole");
    assert!(indices.len() / 3 < 2 * 60 * 24, "and has fewer triangles than the full grid");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn an_interrupted_run_still_reports_what_it_simulated() {
    let l = load(sample()).unwrap();
    let o = opts(Backend::Cpu);
    o.stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let r = run(&l, &o).unwrap();
    assert_eq!(r.summary.stop_reason, "interrupted");
    assert_eq!(r.summary.deposited + r.summary.moving, r.summary.particles_released);
    assert_eq!(r.summary.time_series.len(), 1);
}

#[test]
fn a_mask_grid_releases_over_its_set_samples() {
    use bevy_avalanche::terrain::asc::{AscHeader, write_asc};
    let base = sample();
    let l = load(base.clone()).unwrap();
    let (w, d) = (l.map.width, l.map.depth);
    let dir = std::env::temp_dir().join(format!("avalanche_mask_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let header = AscHeader { ncols: w, nrows: d, lower_left_center: Default::default(), cellsize: 1.0, nodata: None };
    let values: Vec<f32> = (0..w * d).map(|i| if (4..8).contains(&(i % w)) && (9..15).contains(&(i / w)) { 1.0 } else { 0.0 }).collect();
    std::fs::write(dir.join("mask.asc"), write_asc(&header, &values)).unwrap();
    let file = dir.join("scenario.ron");
    let mut s = base;
    s.releases[0].polygon.clear();
    s.releases[0].mask = Some("mask.asc".into());
    let masked = LoadedScenario::from_scenario(s.clone(), &file).unwrap();
    assert!(masked.particles.iter().all(|p| (3.5..8.5).contains(&p.position().x) && (8.5..15.5).contains(&p.position().z)));
    assert!(masked.particles.len() >= 20, "{} particles", masked.particles.len());
    std::fs::write(dir.join("mask.asc"), write_asc(&AscHeader { ncols: 3, nrows: 2, ..header }, &[1.0; 6])).unwrap();
    let err = LoadedScenario::from_scenario(s, &file).unwrap_err().to_string();
    assert!(err.contains("releases[0].mask") && err.contains("3 × 2"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_release_of_too_many_particles_is_refused_before_allocating() {
    let mut s = sample();
    s.terrain = Some(avalanche_run::scenario::file::TerrainSpec::Incline {
        angle_deg: 22.0,
        length: 4000.0,
        runout_angle_deg: 0.0,
        runout: 0.0,
        width: 4000.0,
        cell_size: 4.0,
    });
    s.releases[0].polygon = vec![(1.0, 1.0), (3999.0, 1.0), (3999.0, 3999.0), (1.0, 3999.0)];
    s.releases[0].depth = Some(3.0);
    let err = load(s).unwrap_err();
    assert!(err.contains("releases[0]") && err.contains("only 16777216 fit"), "{err}");
}

/// The AvaFrame comparison's scenarios (run by `assets/scenarios/validation/run.sh`, whose
/// terrains that script generates) stay readable, with com1DFA's friction, density and release.
#[test]
fn the_avaframe_validation_scenarios_parse() {
    use avalanche_run::scenario::file::FrictionSpec;
    for name in ["parabola", "helix"] {
        let s = Scenario::read(Path::new(&format!("assets/scenarios/validation/{name}.ron"))).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.friction, Some(FrictionSpec::SamosAt { mu: 0.155 }), "{name}");
        assert!(!s.cohesion && s.stop_energy == 0.01, "{name}");
        assert_eq!((s.releases.len(), s.releases[0].depth, s.releases[0].density, s.releases[0].polygon.len()), (1, Some(1.0), 200.0, 4), "{name}");
    }
}

/// A release over a NODATA hole carries the mass of the snow over terrain only: the hole's share
/// of the area is not released (nor piled onto the rest).
#[test]
fn a_release_over_a_nodata_hole_leaves_out_the_hole() {
    use bevy::math::Vec2;
    use bevy_avalanche::sim::spawn::{ReleaseZone, release_particles};
    use bevy_avalanche::terrain::{Heightmap, TerrainPlanes};
    let mut map = Heightmap::flat(32, 1.0, 0.0);
    // A hole of 4 × 4 cells (samples 10..=14 in x and z void every triangle touching them).
    for z in 10..=14 {
        for x in 10..=14 {
            map.heights[z * 33 + x] = f32::NAN;
        }
    }
    let planes = TerrainPlanes::from_heightmap(&map, 1);
    // A 16 m × 16 m release around it: the hole voids cells 9..15, 6 m × 6 m of it.
    let zone = ReleaseZone::rect(Vec2::new(12.0, 12.0), Vec2::new(8.0, 8.0), 1.0);
    let ps = release_particles(&zone, &planes, 0.5, u64::MAX).unwrap();
    assert!(ps.iter().all(|p| planes.contains(p.position().x, p.position().z)), "none over the hole");
    let mass: f64 = ps.iter().map(|p| p.mass() as f64).sum();
    let expected = 300.0 * (256.0 - 36.0);
    assert!((mass - expected).abs() < 0.05 * expected, "{mass} kg, ρ·(A − hole) = {expected} kg");
}

/// The output the writer in [`atomic_write_child`] rewrites: 16 MiB of one byte value a version.
const ATOMIC_LEN: usize = 16 << 20;

/// Run only by [`an_output_killed_mid_write_is_old_or_new_never_truncated`] (in a child process
/// that it kills): rewrites the file named by `AVALANCHE_ATOMIC_TARGET` with a new version, over
/// and over, as the runner writes its outputs.
#[test]
#[ignore = "a helper process of the atomic-write test"]
fn atomic_write_child() {
    let Some(target) = std::env::var_os("AVALANCHE_ATOMIC_TARGET") else {
        return;
    };
    for version in 0u32.. {
        avalanche_run::atomic::write(Path::new(&target), vec![(version % 250) as u8 + 1; ATOMIC_LEN]).unwrap();
    }
}

#[test]
fn an_output_killed_mid_write_is_old_or_new_never_truncated() {
    let dir = crate::common::scratch("atomic");
    let target = dir.join("summary.json");
    for trial in 0..4u64 {
        let mut child = crate::common::helper_process("scenario::atomic_write_child", "AVALANCHE_ATOMIC_TARGET", &target)
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let started = std::time::Instant::now();
        while !target.exists() && started.elapsed().as_secs() < 30 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        // SIGKILL at a moment that falls in the middle of some write.
        std::thread::sleep(std::time::Duration::from_millis(40 + 37 * trial));
        child.kill().unwrap();
        child.wait().unwrap();
        let bytes = std::fs::read(&target).unwrap();
        assert_eq!(bytes.len(), ATOMIC_LEN, "trial {trial}: a truncated output");
        assert!(bytes.iter().all(|&b| b == bytes[0]) && bytes[0] != 0, "trial {trial}: a mixed output");
    }
    // What a kill can leave besides the output: temporary files, never another name.
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        assert!(name == "summary.json" || name.starts_with(".tmp"), "left behind: {name}");
    }
}
