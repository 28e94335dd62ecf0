//! Turns a scenario file into terrain, particles and validated coefficients.

use std::path::{Path, PathBuf};

use bevy::math::{DVec2, Vec2};

use super::file::{FrictionSpec, ReleaseSpec, Scenario, ScenarioError, TerrainSpec};
use crate::gis::shp::{read_line, read_polygons};
use crate::gis::{Crs, Georef, read_dem};
use bevy_avalanche::params::{ActiveParams, FrictionLaw, SimSettings};
use bevy_avalanche::sim::layout::Particle;
use bevy_avalanche::sim::spawn::{DepthAxis, ReleaseError, ReleaseShape, ReleaseZone, release_particles};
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
    /// The grid and CRS outputs are written with (the DEM's for `.asc` and GeoTIFF).
    pub georef: Georef,
    /// Terrain coordinates ↔ world (x, z).
    pub frame: MapFrame,
    /// The runout path in world (x, z), top first, if the scenario gives one.
    pub path: Option<Vec<Vec2>>,
    /// Inputs the run does not use, and other notes for the summary.
    pub warnings: Vec<String>,
    /// The resistance areas' coefficient per terrain cell (row-major; empty: none).
    pub resistance: Vec<f32>,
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

/// The analytic incline: +x falls at `angle`, then at `runout_angle`, across `width` in z; `Err`
/// where that is not a heightmap of two samples a side at least (a cell as large as the incline,
/// or infinite).
pub fn incline_heightmap(angle_deg: f32, length: f32, runout_angle_deg: f32, runout: f32, width: f32, cell: f32) -> Result<Heightmap, String> {
    let (nx, nz) = (((length + runout) / cell).ceil() as u32 + 1, (width / cell).ceil() as u32 + 1);
    let (t1, t2) = (angle_deg.to_radians().tan(), runout_angle_deg.to_radians().tan());
    let top = length * t1 + runout * t2;
    let heights = (0..nx * nz)
        .map(|i| {
            let x = (i % nx) as f32 * cell;
            if x <= length { top - x * t1 } else { top - length * t1 - (x - length) * t2 }
        })
        .collect();
    Heightmap::new(nx, nz, cell, Vec2::ZERO, heights).map_err(|e| format!("the incline is no heightmap: {e:?}"))
}

/// Where the world's (x, z) lie in the terrain's coordinates: for a DEM x = easting − `west`,
/// z = `north` − northing (the north-west sample at the origin); other terrains are in world
/// coordinates already.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapFrame {
    pub west: f64,
    pub north: f64,
    /// Whether terrain coordinates are a DEM's easting/northing.
    pub geographic: bool,
}

impl MapFrame {
    pub const WORLD: Self = Self { west: 0.0, north: 0.0, geographic: false };

    /// The frame of a DEM's grid.
    pub fn of(header: &AscHeader) -> Self {
        Self { west: header.lower_left_center.x, north: header.lower_left_center.y + (header.nrows - 1) as f64 * header.cellsize, geographic: true }
    }

    pub fn to_world(&self, p: DVec2) -> Vec2 {
        if self.geographic { Vec2::new((p.x - self.west) as f32, (self.north - p.y) as f32) } else { p.as_vec2() }
    }

    pub fn to_map(&self, p: Vec2) -> DVec2 {
        if self.geographic { DVec2::new(self.west + p.x as f64, self.north - p.y as f64) } else { p.as_dvec2() }
    }
}

/// A release area ready to lay: where it came from (for errors), its outline and thickness.
struct Area {
    field: String,
    shape: ReleaseShape,
    depth: f32,
}

impl LoadedScenario {
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        Self::from_scenario(Scenario::read(path)?, path)
    }

    /// Builds everything a run needs; every error names the file and the field.
    pub fn from_scenario(mut s: Scenario, file: &Path) -> Result<Self, ScenarioError> {
        let err = |field: &str, msg: String| ScenarioError::new(file, format!("{field}: {msg}"));
        let mut warnings = super::avaframe::resolve(&mut s, file)?;
        let base = file.parent().unwrap_or(Path::new("."));
        let read = |p: &Path| std::fs::read(base.join(p)).map_err(|e| err("terrain.path", format!("{}: {e}", base.join(p).display())));
        let Some(terrain) = &s.terrain else {
            return Err(err("terrain", "missing: give a terrain or an avaframe folder".into()));
        };
        let (map, georef, frame): (Heightmap, Option<Georef>, MapFrame) = match terrain {
            TerrainSpec::Asc { path } | TerrainSpec::GeoTiff { path } => {
                let (georef, map) = read_dem(&base.join(path)).map_err(|e| err("terrain.path", e.to_string()))?;
                let frame = MapFrame::of(&georef.header);
                (map, Some(georef), frame)
            }
            TerrainSpec::Png { path, cell_size, min_height, max_height } => {
                let map = parse_png(&read(path)?, *cell_size, *min_height, *max_height).map_err(|e| err("terrain", e.to_string()))?;
                (map, None, MapFrame::WORLD)
            }
            TerrainSpec::Procedural { cells, cell_size, height, seed } => {
                if !(1..=8192).contains(cells) || !(*cell_size > 0.0) || !height.is_finite() {
                    return Err(err("terrain", "procedural cells must be 1..=8192, cell_size > 0, height finite".into()));
                }
                let map = ProceduralMountain { cells: *cells, cell_size: *cell_size, height: *height, seed: *seed }.build();
                (map, None, MapFrame::WORLD)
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
                let map = incline_heightmap(*angle_deg, *length, *runout_angle_deg, *runout, *width, *cell_size).map_err(|e| err("terrain", e))?;
                (map, None, MapFrame::WORLD)
            }
        };
        // Heights relative to the lowest sample (x and z already start at the terrain's corner).
        let mut map = map;
        let elevation_origin = map.height_range().0;
        map.heights.iter_mut().for_each(|h| *h -= elevation_origin);
        let georef = georef.unwrap_or(Georef {
            header: AscHeader { ncols: map.width, nrows: map.depth, lower_left_center: DVec2::ZERO, cellsize: map.cell_size as f64, nodata: Some(-9999.0) },
            crs: Crs::default(),
        });
        let planes = TerrainPlanes::from_heightmap(&map, 1);

        let mut dem = s.dem.unwrap_or(s.preset.preset().dem);
        if let Some(k) = s.contact_spring {
            dem.spring = k;
            dem.validate().map_err(|e| err("contact_spring", e.to_string()))?;
        }
        let mut params = ActiveParams::try_new(
            dem,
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
        if let Some(k) = s.earth_pressure {
            params.terrain.earth_pressure = k;
            params.terrain.validate().map_err(|e| err("earth_pressure", e.to_string()))?;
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
            let ground = Ground { map: &map, planes: &planes, frame: &frame, crs: &georef.crs, radius: s.particle_radius };
            let areas = release_areas(r, &format!("releases[{i}]"), base, &ground, &err)?;
            for area in areas {
                let highest = match &area.shape {
                    ReleaseShape::Polygon(corners) => corners.clone(),
                    shape => shape_samples(shape),
                };
                for p in highest {
                    let h = planes.height_at(p.x, p.y).unwrap_or(f32::NEG_INFINITY);
                    if h > release_top.y {
                        release_top = bevy::math::Vec3::new(p.x, h, p.y);
                    }
                }
                let depth_axis = if r.vertical { DepthAxis::Vertical } else { DepthAxis::SlopeNormal };
                let zone = ReleaseZone {
                    shape: area.shape,
                    depth: area.depth,
                    depth_axis,
                    radius: s.particle_radius,
                    density: r.density,
                    velocity: Default::default(),
                };
                let room = MAX_PARTICLES - particles.len() as u64;
                let field = &area.field;
                let released = release_particles(&zone, &planes, s.particle_radius, room).map_err(|e| match e {
                    ReleaseError::BadDepth(_) | ReleaseError::Empty => err(&format!("{field}.depth"), format!("{e}: it releases no particles")),
                    ReleaseError::TooMany(..) => err(field, format!("{e} (the limit is {MAX_PARTICLES})")),
                    other => err(field, other.to_string()),
                })?;
                volume += released.iter().map(|p| f64::from(p.mass() / r.density)).sum::<f64>();
                particles.extend(released);
            }
        }
        let path = match (&s.runout.path, &s.runout.shapefile) {
            (p, None) if p.is_empty() => None,
            (p, None) => Some(p.iter().map(|&(x, y)| frame.to_world(DVec2::new(x, y))).collect::<Vec<_>>()),
            (p, Some(shp)) if p.is_empty() => {
                let (line, crs) = read_line(&base.join(shp)).map_err(|e| err("runout.shapefile", e.to_string()))?;
                check_crs(&georef.crs, &crs, "runout.shapefile", &err)?;
                Some(line.into_iter().map(|p| frame.to_world(p)).collect())
            }
            _ => return Err(err("runout", "give a path or a shapefile, not both".into())),
        };
        if let Some(path) = &path {
            if path.len() < 2 {
                return Err(err("runout.path", "a path needs at least 2 points".into()));
            }
            if let Some(p) = path.iter().find(|p| !planes.contains(p.x, p.y)) {
                let m = frame.to_map(*p);
                return Err(err("runout.path", format!("point ({}, {}) lies outside the terrain", m.x, m.y)));
            }
        }
        if !s.runout.threshold().is_finite() || s.runout.threshold() < 0.0 || s.runout.half_width.is_some_and(|w| !(w > 0.0)) {
            return Err(err("runout", "threshold must be >= 0 and half_width > 0".into()));
        }
        if let Some(t) = s.outputs.time_steps.iter().find(|t| !(t.is_finite() && **t >= 0.0 && **t <= s.duration)) {
            return Err(err("outputs.time_steps", format!("{t} s must lie within 0..={} s (the duration)", s.duration)));
        }
        if s.outputs.peak_interval.is_some_and(|t| !(t.is_finite() && t >= 0.0)) {
            return Err(err("outputs.peak_interval", "must be >= 0 s".into()));
        }
        let resistance = resistance_field(&s, base, &planes, &frame, &georef.crs, &err)?;
        if !resistance.is_empty() && !matches!(params.terrain.friction_law, FrictionLaw::Voellmy | FrictionLaw::SamosAt) {
            return Err(err("resistance", "resistance areas act through the depth-averaged friction laws: choose Voellmy or SamosAt".into()));
        }
        if !georef.crs.is_known() && frame.geographic {
            warnings.push("the DEM has no CRS (no .prj beside it, no GeoKeys): outputs carry none".into());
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
            georef,
            frame,
            path,
            warnings,
            resistance,
            planes,
            particles,
            params,
            release_top,
            elevation_origin: f64::from(elevation_origin),
            deposit_density,
        })
    }
}

/// The positions of a mask's set samples.
fn shape_samples(shape: &ReleaseShape) -> Vec<Vec2> {
    match shape {
        ReleaseShape::Mask { origin, cell, width, set } => set
            .iter()
            .enumerate()
            .filter(|(_, s)| **s)
            .map(|(i, _)| *origin + Vec2::new((i as u32 % width) as f32, (i as u32 / width) as f32) * *cell)
            .collect(),
        _ => Vec::new(),
    }
}

type ErrFn<'a> = dyn Fn(&str, String) -> ScenarioError + 'a;

/// A shapefile's CRS against the DEM's: refused when both are known and differ (we do not
/// reproject).
fn check_crs(dem: &Crs, other: &Crs, field: &str, err: &ErrFn) -> Result<(), ScenarioError> {
    if dem.same_as(other) == Some(false) {
        return Err(err(field, format!("its CRS ({}) is not the DEM's ({}); reproject it to the DEM's CRS", other.name(), dem.name())));
    }
    Ok(())
}

/// Whether `p` lies in one of `outer` and none of `holes` (even-odd, as a release polygon).
fn in_feature(outer: &[ReleaseShape], holes: &[ReleaseShape], p: Vec2) -> bool {
    outer.iter().any(|r| r.contains(p)) && !holes.iter().any(|h| h.contains(p))
}

/// What release areas are laid on: the terrain, its frame and CRS, and the particle radius (m).
struct Ground<'a> {
    map: &'a Heightmap,
    planes: &'a TerrainPlanes,
    frame: &'a MapFrame,
    crs: &'a Crs,
    radius: f32,
}

/// The areas one release entry lays, each with its field name for errors.
fn release_areas(r: &ReleaseSpec, field: &str, base: &Path, g: &Ground, err: &ErrFn) -> Result<Vec<Area>, ScenarioError> {
    let (map, planes, frame, crs) = (g.map, g.planes, g.frame, g.crs);
    let corners_on_terrain = |ring: &[Vec2], f: &str| match ring.iter().find(|p| !planes.contains(p.x, p.y)) {
        Some(p) => {
            let m = frame.to_map(*p);
            Err(err(f, format!("corner at ({}, {}) lies outside the terrain", m.x, m.y)))
        }
        None => Ok(()),
    };
    let need_depth = |what: &str| r.depth.ok_or_else(|| err(&format!("{field}.depth"), format!("a {what} release needs a depth (m)")));
    match (&r.mask, r.polygon.len(), &r.shapefile) {
        (Some(path), 0, None) => {
            let mfield = format!("{field}.mask");
            let text = std::fs::read_to_string(base.join(path)).map_err(|e| err(&mfield, format!("{}: {e}", base.join(path).display())))?;
            let (_, mask) = parse_asc(&text).map_err(|e| err(&mfield, e.to_string()))?;
            if (mask.width, mask.depth) != (map.width, map.depth) {
                return Err(err(&mfield, format!("{} × {} samples; the terrain has {} × {}", mask.width, mask.depth, map.width, map.depth)));
            }
            let set: Vec<bool> = mask.heights.iter().map(|&v| v > 0.0).collect();
            let shape = ReleaseShape::Mask { origin: map.origin, cell: map.cell_size, width: map.width, set: std::sync::Arc::new(set) };
            Ok(vec![Area { field: field.into(), shape, depth: need_depth("mask")? }])
        }
        (None, n, None) if n >= 3 => {
            let polygon: Vec<Vec2> = r.polygon.iter().map(|&(x, y)| frame.to_world(DVec2::new(x, y))).collect();
            corners_on_terrain(&polygon, &format!("{field}.polygon"))?;
            Ok(vec![Area { field: field.into(), shape: ReleaseShape::Polygon(polygon), depth: need_depth("polygon")? }])
        }
        (None, 0, Some(path)) => {
            let sfield = format!("{field}.shapefile");
            let (features, shp_crs) = read_polygons(&base.join(path)).map_err(|e| err(&sfield, e.to_string()))?;
            check_crs(crs, &shp_crs, &sfield, err)?;
            let attribute = r.thickness_attribute.as_deref().unwrap_or("thickness");
            let mut areas = Vec::new();
            for (k, f) in features.iter().enumerate() {
                let ffield = format!("{sfield} feature {k}");
                let depth = match r.depth {
                    Some(d) => d,
                    None => f.number(attribute).map_err(|m| err(&ffield, format!("{m}; or give the release a depth")))? as f32,
                };
                let rings: Vec<Vec<Vec2>> = f.outer.iter().map(|ring| ring.iter().map(|&p| frame.to_world(p)).collect()).collect();
                for ring in &rings {
                    corners_on_terrain(ring, &ffield)?;
                }
                if f.holes.is_empty() {
                    areas.extend(rings.into_iter().map(|ring| Area { field: ffield.clone(), shape: ReleaseShape::Polygon(ring), depth }));
                    continue;
                }
                // Holes: the samples of a fine mask (a particle radius or a DEM cell, whichever is
                // finer) inside an outer ring and no hole.
                let (lo, hi) = rings.iter().flatten().fold((Vec2::INFINITY, Vec2::NEG_INFINITY), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
                let outer: Vec<ReleaseShape> = rings.into_iter().map(ReleaseShape::Polygon).collect();
                let holes: Vec<ReleaseShape> = f.holes.iter().map(|ring| ReleaseShape::Polygon(ring.iter().map(|&p| frame.to_world(p)).collect())).collect();
                let cell = map.cell_size.min(g.radius);
                let size = ((hi - lo) / cell).ceil().as_uvec2() + 1;
                let set: Vec<bool> =
                    (0..size.x * size.y).map(|i| in_feature(&outer, &holes, lo + Vec2::new((i % size.x) as f32, (i / size.x) as f32) * cell)).collect();
                areas.push(Area { field: ffield, shape: ReleaseShape::Mask { origin: lo, cell, width: size.x, set: std::sync::Arc::new(set) }, depth });
            }
            Ok(areas)
        }
        (None, 0, None) => Err(err(field, "give a polygon, a mask or a shapefile".into())),
        (None, n, None) => Err(err(&format!("{field}.polygon"), format!("a polygon needs at least 3 corners, it has {n}"))),
        _ => Err(err(field, "give one of a polygon, a mask or a shapefile".into())),
    }
}

/// The resistance areas' coefficient per terrain cell: a cell whose centre lies in a feature
/// (in an outer ring and none of its holes) takes the area's coefficient (the largest, where
/// areas overlap). Empty when the scenario has none.
fn resistance_field(s: &Scenario, base: &Path, planes: &TerrainPlanes, frame: &MapFrame, crs: &Crs, err: &ErrFn) -> Result<Vec<f32>, ScenarioError> {
    if s.resistance.is_empty() {
        return Ok(Vec::new());
    }
    let (w, d) = (planes.cells.x, planes.cells.y);
    let mut field = vec![0.0f32; (w * d) as usize];
    for (i, r) in s.resistance.iter().enumerate() {
        let field_name = format!("resistance[{i}]");
        let c = r.coefficient.unwrap_or(super::file::DEFAULT_RESISTANCE);
        if !(c.is_finite() && c >= 0.0) {
            return Err(err(&format!("{field_name}.coefficient"), format!("{c} must be >= 0")));
        }
        let path = base.join(&r.shapefile);
        let (features, shp_crs) = read_polygons(&path).map_err(|e| err(&format!("{field_name}.shapefile"), e.to_string()))?;
        check_crs(crs, &shp_crs, &format!("{field_name}.shapefile"), err)?;
        let world = |ring: &Vec<DVec2>| ReleaseShape::Polygon(ring.iter().map(|&p| frame.to_world(p)).collect());
        for f in &features {
            let (outer, holes): (Vec<ReleaseShape>, Vec<ReleaseShape>) = (f.outer.iter().map(world).collect(), f.holes.iter().map(world).collect());
            // Only the cells within the feature's bounds can lie in it.
            let (lo, hi) =
                f.outer.iter().flatten().fold((Vec2::INFINITY, Vec2::NEG_INFINITY), |(lo, hi), p| (lo.min(frame.to_world(*p)), hi.max(frame.to_world(*p))));
            let to_cell = |p: Vec2| ((p - planes.origin) / planes.cell_size - 0.5).clamp(Vec2::ZERO, Vec2::new(w as f32 - 1.0, d as f32 - 1.0));
            let (lo, hi) = (to_cell(lo).floor().as_uvec2(), to_cell(hi).ceil().as_uvec2());
            for z in lo.y..=hi.y {
                for x in lo.x..=hi.x {
                    let p = planes.origin + (Vec2::new(x as f32, z as f32) + 0.5) * planes.cell_size;
                    if in_feature(&outer, &holes, p) {
                        let cell = &mut field[(z * w + x) as usize];
                        *cell = cell.max(c);
                    }
                }
            }
        }
    }
    Ok(field)
}
