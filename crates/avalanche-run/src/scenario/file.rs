//! The scenario file (RON): terrain, release areas, coefficients, duration and outputs.
//! `assets/scenarios/incline.ron` is a commented sample.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use bevy_avalanche::params::{DemParams, SnowPreset};

/// Where the terrain comes from; paths are relative to the scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum TerrainSpec {
    /// An ESRI ASCII grid (its `.prj` beside it, if any, names the CRS); release polygons are in
    /// its easting/northing.
    Asc { path: PathBuf },
    /// A single-band GeoTIFF, north up; as `Asc`.
    GeoTiff { path: PathBuf },
    /// A 16-bit grayscale PNG: black at `min_height`, white at `max_height` (m).
    Png { path: PathBuf, cell_size: f32, min_height: f32, max_height: f32 },
    /// The seeded procedural mountain.
    Procedural { cells: u32, cell_size: f32, height: f32, seed: i32 },
    /// The analytic validation surface: a plane inclined at `angle_deg` falling along +x for
    /// `length` m, then a run-out inclined at `runout_angle_deg` (0: flat) for `runout` m.
    Incline { angle_deg: f32, length: f32, runout_angle_deg: f32, runout: f32, width: f32, cell_size: f32 },
}

/// One release area: a polygon, a mask grid of the terrain's shape, or the polygon features of
/// a shapefile (one of the three).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReleaseSpec {
    /// Corners in the terrain's own coordinates (m).
    #[serde(default)]
    pub polygon: Vec<(f64, f64)>,
    /// An ESRI ASCII grid with the terrain's rows and columns: snow is released over the samples
    /// whose value is above zero.
    #[serde(default)]
    pub mask: Option<PathBuf>,
    /// An ESRI shapefile of polygons in the terrain's CRS; each feature releases its
    /// `thickness_attribute` (m) unless `depth` is given. A feature with holes is released over
    /// the terrain samples inside it.
    #[serde(default)]
    pub shapefile: Option<PathBuf>,
    /// The shapefile attribute holding each feature's thickness (m); default `thickness`
    /// (AvaFrame's).
    #[serde(default)]
    pub thickness_attribute: Option<String>,
    /// Release thickness (m); required for a polygon or a mask, and for a shapefile it replaces
    /// the features' own.
    #[serde(default)]
    pub depth: Option<f32>,
    /// `false` (the default): thicknesses are measured normal to the slope (AvaFrame's `relTh`);
    /// `true`: vertically.
    #[serde(default)]
    pub vertical: bool,
    /// Snow density (kg/m³); the flow depth field counts the released snow at this density.
    #[serde(default = "default_density")]
    pub density: f32,
}

fn default_density() -> f32 {
    bevy_avalanche::sim::spawn::DEFAULT_DENSITY
}

/// A resistance area (forest): the polygons of a shapefile where the depth-averaged friction
/// laws decelerate the flow by a further c_res·u²/h (per unit mass; AvaFrame com1DFA's `cResH`
/// drag, a force ρ·A·c_res·u² on a column of base A), h the flow depth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResistanceSpec {
    pub shapefile: PathBuf,
    /// c_res (dimensionless); default 0.01, AvaFrame's `cResH`.
    #[serde(default)]
    pub coefficient: Option<f32>,
}

/// AvaFrame com1DFA's default resistance coefficient `cResH`.
pub const DEFAULT_RESISTANCE: f32 = 0.01;

/// The coefficient preset the scenario starts from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PresetSpec {
    /// Granular contacts, dry snow (the default).
    DryIcy,
    /// Granular contacts, wet cohesive snow.
    WetSlushy,
    /// The paper's contact law (viscous damping and shear) and viscous terrain friction.
    Paper,
}

impl PresetSpec {
    pub fn preset(self) -> SnowPreset {
        match self {
            Self::DryIcy => SnowPreset::DRY_ICY,
            Self::WetSlushy => SnowPreset::WET_SLUSHY,
            Self::Paper => SnowPreset::PAPER,
        }
    }
}

/// The terrain friction law and its coefficients (see `FrictionLaw`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum FrictionSpec {
    /// The paper's velocity-proportional law, decay `rate` in 1/s.
    Viscous { rate: f32 },
    /// Coulomb friction, `mu` = tan(friction angle).
    Coulomb { mu: f32 },
    /// Voellmy: Coulomb `mu` plus turbulence `xi` (m/s²).
    Voellmy { mu: f32, xi: f32 },
    /// samosAT (AvaFrame com1DFA's default law) with tan δ = `mu` and AvaFrame's constants.
    SamosAt { mu: f32 },
}

/// What to write besides `summary.json`: the rasters on the DEM's grid, each as `.asc` (with a
/// `.prj` when the CRS is known) and GeoTIFF, plus a PNG map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Deposit thickness, slope-normal (m): `deposit`.
    #[serde(default = "yes")]
    pub deposit: bool,
    /// Peak flow velocity (m/s): `peak_speed`.
    #[serde(default = "yes")]
    pub peak_speed: bool,
    /// Peak slope-normal flow thickness (m): `peak_thickness`.
    #[serde(default = "yes")]
    pub peak_thickness: bool,
    /// Peak pressure ρ·v² (kPa): `peak_pressure`.
    #[serde(default = "yes")]
    pub peak_pressure: bool,
    /// Peak travel angle (degrees): `peak_travel_angle`.
    #[serde(default = "yes")]
    pub travel_angle: bool,
    /// Write the `.asc` grids.
    #[serde(default = "yes")]
    pub asc: bool,
    /// Write the GeoTIFFs.
    #[serde(default = "yes")]
    pub geotiff: bool,
    /// How often the peaks are taken (s, simulated): default 0.05; 0 takes them every substep.
    #[serde(default)]
    pub peak_interval: Option<f32>,
    /// Simulated times (s) at which the flow thickness and speed rasters are written as well
    /// (`thickness_t<t>`, `speed_t<t>`, at the first peak sample at or after each).
    #[serde(default)]
    pub time_steps: Vec<f32>,
    /// Write every particle every K substeps to `snapshots.bin` (layout in `outputs.rs`).
    #[serde(default)]
    pub snapshots_every: Option<u32>,
}

fn yes() -> bool {
    true
}

impl Default for OutputSpec {
    fn default() -> Self {
        Self {
            deposit: true,
            peak_speed: true,
            peak_thickness: true,
            peak_pressure: true,
            travel_angle: true,
            asc: true,
            geotiff: true,
            peak_interval: None,
            time_steps: Vec::new(),
            snapshots_every: None,
        }
    }
}

/// A scenario as written in its file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// An AvaFrame avalanche folder (`Inputs/` with one DEM, `REL/`, `RES/`, `LINES/`), relative
    /// to the scenario file: it gives the terrain, the release areas (every `REL/` shapefile, each
    /// feature's `thickness`) and the runout path (`LINES/path_aimec.shp`) where those fields are
    /// left out.
    #[serde(default)]
    pub avaframe: Option<PathBuf>,
    /// Required unless `avaframe` gives it.
    #[serde(default)]
    pub terrain: Option<TerrainSpec>,
    #[serde(default)]
    pub releases: Vec<ReleaseSpec>,
    /// Resistance areas (forest), each adding a drag where it lies.
    #[serde(default)]
    pub resistance: Vec<ResistanceSpec>,
    /// Particle radius (m).
    pub particle_radius: f32,
    #[serde(default = "dry")]
    pub preset: PresetSpec,
    /// Replaces the preset's contact coefficients.
    #[serde(default)]
    pub dem: Option<DemParams>,
    /// Spring stiffness k (N/m) of the particle contacts in place of the preset's (or `dem`'s);
    /// 1 ..= 1e8. Softer contacts let a column of particles compress as a depth-averaged flow's
    /// does: AvaFrame's test avalanches take k = 2·10⁴ against the dry preset's 2·10⁵ (README,
    /// under Validation).
    #[serde(default)]
    pub contact_spring: Option<f32>,
    /// Replaces the preset's terrain friction.
    #[serde(default)]
    pub friction: Option<FrictionSpec>,
    /// Earth pressure coefficient k of the depth-averaged laws (`TerrainContact::earth_pressure`:
    /// 0 off, 1 isotropic as com1DFA's default); 0 ..= 10, default the preset's (1).
    #[serde(default)]
    pub earth_pressure: Option<f32>,
    /// `false` turns off the preset's cohesion: particle attraction β and terrain attraction.
    #[serde(default = "yes")]
    pub cohesion: bool,
    /// Simulated time at most (s).
    pub duration: f32,
    /// Speed (m/s) below which a particle counts as deposited at the end (default 0.1); ≥ 0.
    #[serde(default)]
    pub stop_speed: Option<f32>,
    /// Stop once the kinetic energy has fallen below this fraction of its peak, as operational
    /// models do (AvaFrame's `stopCrit`); 0 runs the whole duration. Default 0.01; 0 ..< 1.
    #[serde(default = "stop_energy")]
    pub stop_energy: f32,
    /// Requested substep (s); lowered to the contact time's bound when needed.
    #[serde(default)]
    pub dt: Option<f32>,
    #[serde(default)]
    pub outputs: OutputSpec,
    /// The thalweg runout and its threshold.
    #[serde(default)]
    pub runout: RunoutSpec,
    /// Runs of this scenario with some values changed, one after another (see `batch.rs`);
    /// empty: the scenario as written.
    #[serde(default)]
    pub variations: Vec<Variation>,
    /// Every combination of these values, after `variations`.
    #[serde(default)]
    pub sweep: Sweep,
}

/// One run's changes to its scenario; what is left out stays as written.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variation {
    /// Its folder's name; default: made from the values.
    #[serde(default)]
    pub name: Option<String>,
    /// Replaces the friction law and its coefficients.
    #[serde(default)]
    pub friction: Option<FrictionSpec>,
    /// Replaces μ (tan δ) of the scenario's friction law (Coulomb, Voellmy, samosAT).
    #[serde(default)]
    pub mu: Option<f32>,
    /// Replaces Voellmy's ξ (m/s²).
    #[serde(default)]
    pub xi: Option<f32>,
    /// Replaces every release's thickness (m).
    #[serde(default)]
    pub depth: Option<f32>,
    #[serde(default)]
    pub particle_radius: Option<f32>,
    #[serde(default)]
    pub preset: Option<PresetSpec>,
}

/// Lists of values whose every combination is run (μ varying slowest).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    #[serde(default)]
    pub mu: Vec<f32>,
    #[serde(default)]
    pub xi: Vec<f32>,
    #[serde(default)]
    pub depth: Vec<f32>,
    #[serde(default)]
    pub particle_radius: Vec<f32>,
}

/// Which peak raster the runout's threshold applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RunoutMeasure {
    /// Peak pressure (kPa).
    Pressure,
    /// Peak flow thickness (m).
    Thickness,
}

/// The path the runout is measured along, as practitioners measure it (AvaFrame's AIMEC): the
/// farthest point along the path whose cross-section has a peak above the threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunoutSpec {
    /// The thalweg, top to bottom, in the terrain's coordinates (m).
    #[serde(default)]
    pub path: Vec<(f64, f64)>,
    /// Or the first polyline of a shapefile.
    #[serde(default)]
    pub shapefile: Option<PathBuf>,
    #[serde(default = "pressure")]
    pub measure: RunoutMeasure,
    /// The threshold: default 1 kPa for pressure, 0.1 m for thickness.
    #[serde(default)]
    pub threshold: Option<f32>,
    /// Half-width (m) of the band about the path whose cells count; default: the whole domain.
    #[serde(default)]
    pub half_width: Option<f32>,
}

fn pressure() -> RunoutMeasure {
    RunoutMeasure::Pressure
}

impl Default for RunoutSpec {
    fn default() -> Self {
        Self { path: Vec::new(), shapefile: None, measure: RunoutMeasure::Pressure, threshold: None, half_width: None }
    }
}

impl RunoutSpec {
    /// The threshold in the measure's unit.
    pub fn threshold(&self) -> f32 {
        self.threshold.unwrap_or(match self.measure {
            RunoutMeasure::Pressure => 1.0,
            RunoutMeasure::Thickness => 0.1,
        })
    }
}

fn stop_energy() -> f32 {
    0.01
}

fn dry() -> PresetSpec {
    PresetSpec::DryIcy
}

/// A scenario error: the file, and what is wrong in it.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct ScenarioError {
    pub file: String,
    pub message: String,
}

impl ScenarioError {
    pub fn new(file: &Path, message: impl Into<String>) -> Self {
        Self { file: file.display().to_string(), message: message.into() }
    }
}

impl Scenario {
    /// Parses scenario text; `file` names it in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Self, ScenarioError> {
        // Optional fields may be written bare (`dt: 0.002`) as well as `Some(0.002)`.
        let options = ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME);
        options.from_str(text).map_err(|e| ScenarioError::new(file, e.to_string()))
    }

    /// Reads and parses a scenario file.
    pub fn read(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::new(path, e.to_string()))?;
        Self::parse(&text, path)
    }
}
