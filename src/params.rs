//! Authoring resources for the model's coefficients (model.md §3–5), their validation and presets.
//!
//! Users edit [`DemParams`], [`TerrainContact`] and [`SimSettings`]. On every change
//! [`validate_params`] checks them; a valid set becomes [`ActiveParams`] (what the GPU and the CPU
//! oracle read), an invalid one is rejected with a warning and the resource is restored to the
//! last valid values, so no NaN or unstable coefficient ever reaches a kernel.

use bevy::prelude::*;
#[cfg(feature = "ui")]
use bevy_inspector_egui::prelude::{InspectorOptions, ReflectInspectorOptions};
use serde::{Deserialize, Serialize};
use std::f32::consts::PI;

use crate::sim::layout::{FRICTION_COULOMB, FRICTION_VISCOUS, FRICTION_VOELLMY, SimUniform};

/// Substeps per contact time: Δt is kept at or below t_c / this.
pub const STEPS_PER_CONTACT: f32 = 16.0;

/// The valid range and unit of one coefficient: what validation enforces and what the UI's
/// inspector offers (`suffix` is the unit as shown after a number).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValidRange {
    pub min: f32,
    pub max: f32,
    pub suffix: &'static str,
}

/// Every coefficient's [`ValidRange`], one definition for validation and the UI.
pub mod ranges {
    use super::ValidRange;
    const fn r(min: f32, max: f32, suffix: &'static str) -> ValidRange {
        ValidRange { min, max, suffix }
    }
    pub const SPRING: ValidRange = r(1.0, 1e8, " N/m");
    pub const DAMPING: ValidRange = r(0.0, 1e6, " N·s/m");
    pub const SHEAR: ValidRange = r(0.0, 1e6, " N·s/m");
    pub const ATTRACTION: ValidRange = r(0.0, 1e7, " N/m");
    pub const RESTITUTION: ValidRange = r(0.0, 0.999, "");
    pub const FRICTION: ValidRange = r(0.0, 1e4, " 1/s");
    pub const COULOMB_MU: ValidRange = r(0.0, 10.0, "");
    pub const VOELLMY_XI: ValidRange = r(1.0, 1e5, " m/s²");
    pub const TERRAIN_ATTRACTION: ValidRange = r(0.0, 1e3, " m/s²");
    pub const ATTRACTION_RANGE: ValidRange = r(0.0, 100.0, " m");
    pub const GRAVITY: ValidRange = r(-1000.0, 1000.0, " m/s²");
    pub const DT: ValidRange = r(1e-6, 0.1, " s");
}

/// Particle–particle contact coefficients (Eqs. 3–11).
#[derive(Resource, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "ui", derive(InspectorOptions))]
#[reflect(Resource)]
#[cfg_attr(feature = "ui", reflect(InspectorOptions))]
pub struct DemParams {
    /// Spring stiffness k in N/m; valid 1 ..= 1e8.
    #[cfg_attr(feature = "ui", inspector(min = ranges::SPRING.min, max = ranges::SPRING.max, suffix = ranges::SPRING.suffix))]
    pub spring: f32,
    /// Damping μ in N·s/m, on the full relative velocity; valid 0 ..= 1e6.
    #[cfg_attr(feature = "ui", inspector(min = ranges::DAMPING.min, max = ranges::DAMPING.max, suffix = ranges::DAMPING.suffix))]
    pub damping: f32,
    /// Shear α in N·s/m, on the tangential relative velocity; valid 0 ..= 1e6.
    #[cfg_attr(feature = "ui", inspector(min = ranges::SHEAR.min, max = ranges::SHEAR.max, suffix = ranges::SHEAR.suffix))]
    pub shear: f32,
    /// Attraction β in N/m towards a touching neighbour ("gooey lumps"); valid 0 ..= 1e7.
    #[cfg_attr(feature = "ui", inspector(min = ranges::ATTRACTION.min, max = ranges::ATTRACTION.max, suffix = ranges::ATTRACTION.suffix))]
    pub attraction: f32,
}

/// Terrain friction law (model.md §5; the paper's is `Viscous`).
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum FrictionLaw {
    /// The paper's: tangential velocity decays at `friction` per second.
    #[default]
    Viscous,
    /// Coulomb: tangential impulse up to `coulomb_mu` × normal impulse, sticking below it.
    Coulomb,
    /// Voellmy: Coulomb plus a turbulent drag g·|v|²/(ξ·h), h the particle diameter.
    Voellmy,
}

/// Particle–terrain contact (Eqs. 13–15).
#[derive(Resource, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "ui", derive(InspectorOptions))]
#[reflect(Resource)]
#[cfg_attr(feature = "ui", reflect(InspectorOptions))]
pub struct TerrainContact {
    /// Normal restitution e; valid 0 ..< 1.
    #[cfg_attr(feature = "ui", inspector(min = ranges::RESTITUTION.min, max = ranges::RESTITUTION.max, suffix = ranges::RESTITUTION.suffix))]
    pub restitution: f32,
    pub friction_law: FrictionLaw,
    /// Viscous friction rate in 1/s; valid 0 ..= 1e4.
    #[cfg_attr(feature = "ui", inspector(min = ranges::FRICTION.min, max = ranges::FRICTION.max, suffix = ranges::FRICTION.suffix))]
    pub friction: f32,
    /// Coulomb coefficient μ = tan(friction angle); valid 0 ..= 10.
    #[cfg_attr(feature = "ui", inspector(min = ranges::COULOMB_MU.min, max = ranges::COULOMB_MU.max, suffix = ranges::COULOMB_MU.suffix))]
    pub coulomb_mu: f32,
    /// Voellmy turbulence ξ in m/s²; valid 1 ..= 1e5.
    #[cfg_attr(feature = "ui", inspector(min = ranges::VOELLMY_XI.min, max = ranges::VOELLMY_XI.max, suffix = ranges::VOELLMY_XI.suffix))]
    pub voellmy_xi: f32,
    /// Attraction towards the surface in m/s² (Eq. 15); valid 0 ..= 1e3.
    #[cfg_attr(feature = "ui", inspector(min = ranges::TERRAIN_ATTRACTION.min, max = ranges::TERRAIN_ATTRACTION.max, suffix = ranges::TERRAIN_ATTRACTION.suffix))]
    pub attraction: f32,
    /// How far above contact the attraction reaches, in m; valid 0 ..= 100.
    #[cfg_attr(feature = "ui", inspector(min = ranges::ATTRACTION_RANGE.min, max = ranges::ATTRACTION_RANGE.max, suffix = ranges::ATTRACTION_RANGE.suffix))]
    pub attraction_range: f32,
}

/// Integration settings (§4).
#[derive(Resource, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "ui", derive(InspectorOptions))]
#[reflect(Resource)]
#[cfg_attr(feature = "ui", reflect(InspectorOptions))]
pub struct SimSettings {
    /// Gravity in m/s²; each component within ±1000.
    pub gravity: Vec3,
    /// Requested substep Δt in s; valid 1e-6 ..= 0.1. Lowered to t_c/16 when the spring needs it.
    #[cfg_attr(feature = "ui", inspector(min = ranges::DT.min, max = ranges::DT.max, suffix = ranges::DT.suffix))]
    pub dt: f32,
    /// Upper bound on substeps in one frame (1 ..= 10 000); simulated time beyond it is dropped.
    #[cfg_attr(feature = "ui", inspector(min = 1, max = 10_000))]
    pub max_substeps_per_frame: u32,
}

/// A named set of coefficients.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SnowPreset {
    pub dem: DemParams,
    pub terrain: TerrainContact,
}

impl SnowPreset {
    /// Dry, icy snow: stiff, lively, no cohesion, slides far.
    pub const DRY_ICY: Self = Self {
        dem: DemParams { spring: 2.0e5, damping: 1.7e3, shear: 5.0e2, attraction: 0.0 },
        terrain: TerrainContact {
            restitution: 0.2,
            friction_law: FrictionLaw::Viscous,
            friction: 0.3,
            coulomb_mu: 0.2,
            voellmy_xi: 2000.0,
            attraction: 0.5,
            attraction_range: 0.25,
        },
    };
    /// Wet, slushy snow: soft, heavily damped, sticky lumps, high friction.
    pub const WET_SLUSHY: Self = Self {
        dem: DemParams { spring: 5.0e4, damping: 2.3e3, shear: 1.5e3, attraction: 2.0e3 },
        terrain: TerrainContact {
            restitution: 0.05,
            friction_law: FrictionLaw::Viscous,
            friction: 2.0,
            coulomb_mu: 0.5,
            voellmy_xi: 500.0,
            attraction: 2.0,
            attraction_range: 0.5,
        },
    };
}

impl Default for DemParams {
    fn default() -> Self {
        SnowPreset::DRY_ICY.dem
    }
}
impl Default for TerrainContact {
    fn default() -> Self {
        SnowPreset::DRY_ICY.terrain
    }
}
impl Default for SimSettings {
    fn default() -> Self {
        Self { gravity: Vec3::new(0.0, -9.81, 0.0), dt: 0.0035, max_substeps_per_frame: 64 }
    }
}

/// Why a coefficient set was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value} is outside its valid range {range}")]
pub struct InvalidParam {
    pub field: &'static str,
    pub value: String,
    pub range: String,
}

fn check(field: &'static str, v: f32, r: ValidRange) -> Result<(), InvalidParam> {
    if v.is_finite() && v >= r.min && v <= r.max {
        Ok(())
    } else {
        Err(InvalidParam { field, value: v.to_string(), range: format!("{}..={}{}", r.min, r.max, r.suffix) })
    }
}

impl DemParams {
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check("DemParams.spring", self.spring, ranges::SPRING)?;
        check("DemParams.damping", self.damping, ranges::DAMPING)?;
        check("DemParams.shear", self.shear, ranges::SHEAR)?;
        check("DemParams.attraction", self.attraction, ranges::ATTRACTION)
    }

    /// Contact time t_c = π·sqrt(m_eff/k) of two particles of mass `mass` (s).
    pub fn contact_time(&self, mass: f32) -> f32 {
        PI * (0.5 * mass / self.spring).sqrt()
    }
}

impl TerrainContact {
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check("TerrainContact.restitution", self.restitution, ranges::RESTITUTION)?;
        check("TerrainContact.friction", self.friction, ranges::FRICTION)?;
        check("TerrainContact.coulomb_mu", self.coulomb_mu, ranges::COULOMB_MU)?;
        check("TerrainContact.voellmy_xi", self.voellmy_xi, ranges::VOELLMY_XI)?;
        check("TerrainContact.attraction", self.attraction, ranges::TERRAIN_ATTRACTION)?;
        check("TerrainContact.attraction_range", self.attraction_range, ranges::ATTRACTION_RANGE)
    }
}

impl SimSettings {
    pub fn validate(&self) -> Result<(), InvalidParam> {
        for (field, g) in [
            ("SimSettings.gravity.x", self.gravity.x),
            ("SimSettings.gravity.y", self.gravity.y),
            ("SimSettings.gravity.z", self.gravity.z),
        ] {
            check(field, g, ranges::GRAVITY)?;
        }
        check("SimSettings.dt", self.dt, ranges::DT)?;
        if !(1..=10_000).contains(&self.max_substeps_per_frame) {
            return Err(InvalidParam {
                field: "SimSettings.max_substeps_per_frame",
                value: self.max_substeps_per_frame.to_string(),
                range: "1..=10000".into(),
            });
        }
        Ok(())
    }
}

/// The last valid coefficient set: the only source the kernels are fed from.
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct ActiveParams {
    pub dem: DemParams,
    pub terrain: TerrainContact,
    pub settings: SimSettings,
    /// Lightest particle mass spawned so far (kg); sets the contact time.
    pub min_mass: f32,
}

impl Default for ActiveParams {
    fn default() -> Self {
        Self {
            dem: DemParams::default(),
            terrain: TerrainContact::default(),
            settings: SimSettings::default(),
            min_mass: crate::sim::spawn::particle_mass(0.5, crate::sim::spawn::DEFAULT_DENSITY),
        }
    }
}

impl ActiveParams {
    /// Validates a candidate set as a whole.
    pub fn try_new(
        dem: DemParams,
        terrain: TerrainContact,
        settings: SimSettings,
        min_mass: f32,
    ) -> Result<Self, InvalidParam> {
        dem.validate()?;
        terrain.validate()?;
        settings.validate()?;
        Ok(Self { dem, terrain, settings, min_mass })
    }

    /// The substep actually used: the requested Δt, lowered to t_c/16 when the spring is stiffer.
    pub fn stable_dt(&self) -> f32 {
        self.settings.dt.min(self.dem.contact_time(self.min_mass) / STEPS_PER_CONTACT)
    }

    /// Fills the coefficient part of the GPU uniform (grid, terrain and count are set by the caller).
    pub fn write_uniform(&self, u: &mut SimUniform) {
        u.spring = self.dem.spring;
        u.damping = self.dem.damping;
        u.shear = self.dem.shear;
        u.attraction = self.dem.attraction;
        u.gravity = self.settings.gravity;
        u.dt = self.stable_dt();
        let t = &self.terrain;
        u.restitution = t.restitution;
        u.friction_law = match t.friction_law {
            FrictionLaw::Viscous => FRICTION_VISCOUS,
            FrictionLaw::Coulomb => FRICTION_COULOMB,
            FrictionLaw::Voellmy => FRICTION_VOELLMY,
        };
        u.friction = t.friction;
        u.coulomb_mu = t.coulomb_mu;
        u.voellmy_xi = t.voellmy_xi;
        u.terrain_attraction = t.attraction;
        u.attraction_range = t.attraction_range;
    }
}

/// Emitted when a coefficient change is rejected (also logged as a warning).
#[derive(Message, Clone, Debug)]
pub struct ParamsRejected(pub InvalidParam);

/// Validates changed authoring resources; keeps the last valid set on error.
pub fn validate_params(
    mut dem: ResMut<DemParams>,
    mut terrain: ResMut<TerrainContact>,
    mut settings: ResMut<SimSettings>,
    mut active: ResMut<ActiveParams>,
    mut rejected: MessageWriter<ParamsRejected>,
) {
    if !(dem.is_changed() || terrain.is_changed() || settings.is_changed()) {
        return;
    }
    match ActiveParams::try_new(*dem, *terrain, *settings, active.min_mass) {
        Ok(next) => {
            if next.stable_dt() < next.settings.dt {
                warn!(
                    "Δt {} s exceeds t_c/{STEPS_PER_CONTACT} for k = {} N/m; using {} s",
                    next.settings.dt,
                    next.dem.spring,
                    next.stable_dt()
                );
            }
            if *active != next {
                *active = next;
            }
        }
        Err(err) => {
            warn!("rejected avalanche coefficients: {err}; keeping the last valid set");
            rejected.write(ParamsRejected(err));
            *dem = active.dem;
            *terrain = active.terrain;
            *settings = active.settings;
        }
    }
}
