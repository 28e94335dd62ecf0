//! The scenario file (RON): terrain, release areas, coefficients, duration and outputs.
//! `assets/scenarios/incline.ron` is a commented sample.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use bevy_avalanche::params::{DemParams, SnowPreset};

/// Where the terrain comes from; paths are relative to the scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum TerrainSpec {
    /// An ESRI ASCII grid; release polygons are in its easting/northing.
    Asc { path: PathBuf },
    /// A 16-bit grayscale PNG: black at `min_height`, white at `max_height` (m).
    Png { path: PathBuf, cell_size: f32, min_height: f32, max_height: f32 },
    /// The seeded procedural mountain.
    Procedural { cells: u32, cell_size: f32, height: f32, seed: i32 },
    /// The analytic validation surface: a plane inclined at `angle_deg` falling along +x for
    /// `length` m, then a run-out inclined at `runout_angle_deg` (0: flat) for `runout` m.
    Incline { angle_deg: f32, length: f32, runout_angle_deg: f32, runout: f32, width: f32, cell_size: f32 },
}

/// One release area: a polygon, or a mask grid of the terrain's shape.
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
    /// Release thickness (m), measured normal to the slope (AvaFrame's `relTh`).
    pub depth: f32,
    /// Snow density (kg/m³); the flow depth field counts the released snow at this density.
    #[serde(default = "default_density")]
    pub density: f32,
}

fn default_density() -> f32 {
    bevy_avalanche::sim::spawn::DEFAULT_DENSITY
}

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

/// What to write besides `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Deposit depth grid (`deposit.asc`, `deposit.png`).
    #[serde(default = "yes")]
    pub deposit: bool,
    /// Peak speed grid (`peak_speed.asc`, `peak_speed.png`).
    #[serde(default = "yes")]
    pub peak_speed: bool,
    /// Peak slope-normal flow thickness grid (`peak_thickness.asc`, `peak_thickness.png`).
    #[serde(default = "yes")]
    pub peak_thickness: bool,
    /// Write every particle every K substeps to `snapshots.bin` (layout in `outputs.rs`).
    #[serde(default)]
    pub snapshots_every: Option<u32>,
}

fn yes() -> bool {
    true
}

impl Default for OutputSpec {
    fn default() -> Self {
        Self { deposit: true, peak_speed: true, peak_thickness: true, snapshots_every: None }
    }
}

/// A scenario as written in its file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub terrain: TerrainSpec,
    pub releases: Vec<ReleaseSpec>,
    /// Particle radius (m).
    pub particle_radius: f32,
    #[serde(default = "dry")]
    pub preset: PresetSpec,
    /// Replaces the preset's contact coefficients.
    #[serde(default)]
    pub dem: Option<DemParams>,
    /// Replaces the preset's terrain friction.
    #[serde(default)]
    pub friction: Option<FrictionSpec>,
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
        ron::from_str(text).map_err(|e| ScenarioError::new(file, e.to_string()))
    }

    /// Reads and parses a scenario file.
    pub fn read(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::new(path, e.to_string()))?;
        Self::parse(&text, path)
    }
}
