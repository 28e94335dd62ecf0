//! Turns a scenario file into terrain, particles and validated coefficients.

use std::path::{Path, PathBuf};

use bevy::math::{DVec2, Vec2};

use super::file::{FrictionSpec, Scenario, ScenarioError, TerrainSpec};
use bevy_avalanche::params::{ActiveParams, FrictionLaw, SimSettings};
use bevy_avalanche::sim::layout::Particle;
use bevy_avalanche::sim::spawn::{ReleaseError, ReleaseShape, ReleaseZone, release_particles};
use bevy_avalanche::terrain::asc::{AscHeader, parse_asc};
use bevy_avalanche::terrain::png::parse_png;
use bevy_avalanche::terrain::{Heightmap, ProceduralMountain, TerrainPlanes};

/// Most particles a scenario may release.
pub const MAX_PARTICLES: u64 = 1 << 24;

/// A scenario ready to run.
#[derive(Debug, Clone)]
pub struct LoadedScenario {
    pub file: PathBuf,
    pub scenario: Scenario,
    pub map: Heightmap,
    /// The grid header outputs are written with (the input's for `.asc`).
    pub header: AscHeader,
    pub planes: TerrainPlanes,
    pub particles: Vec<Particle>,
    pub params: ActiveParams,
    /// World position of the highest release point.
    pub release_top: bevy::math::Vec3,
    /// Elevation (m) subtracted from the terrain's heights: its lowest sample.
    pub elevation_origin: f64,
    /// Released mass over released volume (kg/m³): turns deposited mass back into depth.
    pub deposit_density: f32,
}

/// The analytic incline: +x falls at `angle`, then at `runout_angle`, across `width` in z.
pub fn incline_heightmap(angle_deg: f32, length: f32, runout_angle_deg: f32, runout: f32, width: f32, cell: f32) -> Heightmap {
    let (nx, nz) = (((length + runout) / cell).ceil() as u32 + 1, (width / cell).ceil() as u32 + 1);
    let (t1, t2) = (angle_deg.to_radians().tan(), runout_angle_deg.to_radians().tan());
    let top = length * t1 + runout * t2;
    let heights = (0..nx * nz)
        .map(|i| {
            let x = (i % nx) as f32 * cell;
            if x <= length { top - x * t1 } else { top - length * t1 - (x - length) * t2 }
        })
        .collect();
    Heightmap::new(nx, nz, cell, Vec2::ZERO, heights).expect("valid incline")
}

/// Maps terrain coordinates (easting, northing) to world (x, z).
type ToWorld = Box<dyn Fn(DVec2) -> Vec2>;

impl LoadedScenario {
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        Self::from_scenario(Scenario::read(path)?, path)
    }

    /// Builds everything a run needs; every error names the file and the field.
    pub fn from_scenario(s: Scenario, file: &Path) -> Result<Self, ScenarioError> {
        let err = |field: &str, msg: String| ScenarioError::new(file, format!("{field}: {msg}"));
        let base = file.parent().unwrap_or(Path::new("."));
        let read = |p: &Path| std::fs::read(base.join(p)).map_err(|e| err("terrain.path", format!("{}: {e}", base.join(p).display())));
        // `to_world` maps terrain coordinates to world (x, z).
        let (map, header, to_world): (Heightmap, Option<AscHeader>, ToWorld) = match &s.terrain {
            TerrainSpec::Asc { path } => {
                let text = String::from_utf8(read(path)?).map_err(|e| err("terrain.path", e.to_string()))?;
                let (h, map) = parse_asc(&text).map_err(|e| err("terrain", e.to_string()))?;
                let north = h.lower_left_center.y + (h.nrows - 1) as f64 * h.cellsize;
                let west = h.lower_left_center.x;
                (map, Some(h), Box::new(move |p: DVec2| Vec2::new((p.x - west) as f32, (north - p.y) as f32)))
            }
            TerrainSpec::Png { path, cell_size, min_height, max_height } => {
                let map = parse_png(&read(path)?, *cell_size, *min_height, *max_height).map_err(|e| err("terrain", e.to_string()))?;
                (map, None, Box::new(|p: DVec2| p.as_vec2()))
            }
            TerrainSpec::Procedural { cells, cell_size, height, seed } => {
                if !(1..=8192).contains(cells) || !(*cell_size > 0.0) || !height.is_finite() {
                    return Err(err("terrain", "procedural cells must be 1..=8192, cell_size > 0, height finite".into()));
                }
                let map = ProceduralMountain { cells: *cells, cell_size: *cell_size, height: *height, seed: *seed }.build();
                (map, None, Box::new(|p: DVec2| p.as_vec2()))
            }
            TerrainSpec::Incline { angle_deg, length, runout_angle_deg, runout, width, cell_size } => {
                let ok = (0.0..89.0).contains(angle_deg)
                    && (0.0..89.0).contains(runout_angle_deg)
                    && *length > 0.0
                    && *runout >= 0.0
                    && *width > 0.0
                    && *cell_size > 0.0;
                if !ok || (length + runout) / cell_size > 16384.0 || width / cell_size > 16384.0 {
                    return Err(err("terrain", "incline angles must be in 0..89°, lengths and cell size positive, at most 16384 cells a side".into()));
                }
                let map = incline_heightmap(*angle_deg, *length, *runout_angle_deg, *runout, *width, *cell_size);
                (map, None, Box::new(|p: DVec2| p.as_vec2()))
            }
        };
        // Heights relative to the lowest sample (x and z already start at the terrain's corner).
        let mut map = map;
        let elevation_origin = map.height_range().0;
        map.heights.iter_mut().for_each(|h| *h -= elevation_origin);
        let header = header.unwrap_or(AscHeader {
            ncols: map.width,
            nrows: map.depth,
            lower_left_center: DVec2::ZERO,
            cellsize: map.cell_size as f64,
            nodata: Some(-9999.0),
        });
        let planes = TerrainPlanes::from_heightmap(&map, 1);

        let mut params = ActiveParams::try_new(
            s.dem.unwrap_or(s.preset.preset().dem),
            s.preset.preset().terrain,
            SimSettings { dt: s.dt.unwrap_or(SimSettings::default().dt), ..Default::default() },
            f32::INFINITY,
        )
        .map_err(|e| err("dem or dt", e.to_string()))?;
        if let Some(f) = s.friction {
            let t = &mut params.terrain;
            match f {
                FrictionSpec::Viscous { rate } => (t.friction_law, t.friction) = (FrictionLaw::Viscous, rate),
                FrictionSpec::Coulomb { mu } => (t.friction_law, t.coulomb_mu) = (FrictionLaw::Coulomb, mu),
                FrictionSpec::Voellmy { mu, xi } => (t.friction_law, t.coulomb_mu, t.voellmy_xi) = (FrictionLaw::Voellmy, mu, xi),
                FrictionSpec::SamosAt { mu } => (t.friction_law, t.coulomb_mu) = (FrictionLaw::SamosAt, mu),
            }
            t.validate().map_err(|e| err("friction", e.to_string()))?;
        }
        if !s.cohesion {
            params.dem.attraction = 0.0;
            params.terrain.attraction = 0.0;
        }
        if !(s.duration.is_finite() && s.duration > 0.0) {
            return Err(err("duration", format!("{} must be > 0 s", s.duration)));
        }
        if let Some(v) = s.stop_speed
            && !(v.is_finite() && v >= 0.0)
        {
            return Err(err("stop_speed", format!("{v} must be >= 0 m/s")));
        }
        if !(s.stop_energy.is_finite() && (0.0..1.0).contains(&s.stop_energy)) {
            return Err(err("stop_energy", format!("{} must be a fraction in 0..1 of the peak kinetic energy", s.stop_energy)));
        }
        if !(s.particle_radius.is_finite() && s.particle_radius > 0.0) {
            return Err(err("particle_radius", format!("{} must be > 0 m", s.particle_radius)));
        }
        if s.releases.is_empty() {
            return Err(err("releases", "at least one release area is needed".into()));
        }

        let mut particles = Vec::new();
        let mut volume = 0.0f64;
        let mut release_top = bevy::math::Vec3::NEG_INFINITY;
        for (i, r) in s.releases.iter().enumerate() {
            let field = format!("releases[{i}]");
            let shape = match (&r.mask, r.polygon.len()) {
                (Some(path), 0) => {
                    let mfield = format!("{field}.mask");
                    let text = std::fs::read_to_string(base.join(path)).map_err(|e| err(&mfield, format!("{}: {e}", base.join(path).display())))?;
                    let (_, mask) = parse_asc(&text).map_err(|e| err(&mfield, e.to_string()))?;
                    if (mask.width, mask.depth) != (map.width, map.depth) {
                        return Err(err(&mfield, format!("{} × {} samples; the terrain has {} × {}", mask.width, mask.depth, map.width, map.depth)));
                    }
                    let set: Vec<bool> = mask.heights.iter().map(|&v| v > 0.0).collect();
                    for (k, _) in set.iter().enumerate().filter(|(_, s)| **s) {
                        let (ix, iz) = (k as u32 % map.width, k as u32 / map.width);
                        let h = map.sample(ix, iz);
                        if h > release_top.y {
                            release_top = bevy::math::Vec3::new(map.origin.x + ix as f32 * map.cell_size, h, map.origin.y + iz as f32 * map.cell_size);
                        }
                    }
                    ReleaseShape::Mask { origin: map.origin, cell: map.cell_size, width: map.width, set: std::sync::Arc::new(set) }
                }
                (None, n) if n >= 3 => {
                    let polygon: Vec<Vec2> = r.polygon.iter().map(|&(x, y)| to_world(DVec2::new(x, y))).collect();
                    if let Some(p) = polygon.iter().find(|p| !planes.contains(p.x, p.y)) {
                        return Err(err(&format!("{field}.polygon"), format!("corner at world ({}, {}) lies outside the terrain", p.x, p.y)));
                    }
                    for p in &polygon {
                        let h = planes.height_at(p.x, p.y).unwrap_or(f32::NEG_INFINITY);
                        if h > release_top.y {
                            release_top = bevy::math::Vec3::new(p.x, h, p.y);
                        }
                    }
                    ReleaseShape::Polygon(polygon)
                }
                (Some(_), _) => {
                    return Err(err(&field, "give a polygon or a mask, not both".into()));
                }
                (None, _) => {
                    return Err(err(&format!("{field}.polygon"), "a polygon needs at least 3 corners".into()));
                }
            };
            let zone = ReleaseZone { shape, depth: r.depth, radius: s.particle_radius, density: r.density, velocity: Default::default() };
            let room = MAX_PARTICLES - particles.len() as u64;
            let released = release_particles(&zone, &planes, s.particle_radius, room).map_err(|e| match e {
                ReleaseError::BadDepth(_) | ReleaseError::Empty => err(&format!("{field}.depth"), format!("{e}: it releases no particles")),
                ReleaseError::TooMany(..) => err(&field, format!("{e} (the limit is {MAX_PARTICLES})")),
                other => err(&field, other.to_string()),
            })?;
            volume += released.iter().map(|p| f64::from(p.mass() / r.density)).sum::<f64>();
            particles.extend(released);
        }
        params.min_mass = particles.iter().map(Particle::mass).fold(f32::INFINITY, f32::min);
        let mass: f64 = particles.iter().map(|p| f64::from(p.mass())).sum();
        let deposit_density = (mass / volume) as f32;
        // The flow depth field counts the released snow's own volume.
        params.terrain.flow_density = deposit_density.clamp(bevy_avalanche::params::ranges::FLOW_DENSITY.min, bevy_avalanche::params::ranges::FLOW_DENSITY.max);
        Ok(Self {
            file: file.to_path_buf(),
            scenario: s,
            map,
            header,
            planes,
            particles,
            params,
            release_top,
            elevation_origin: f64::from(elevation_origin),
            deposit_density,
        })
    }
}
