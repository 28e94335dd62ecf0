//! Authoring resources for the model's coefficients (model.md §3–5), their validation and presets.
//!
//! Users edit [`DemParams`], [`TerrainContact`] and [`SimSettings`]. On every change
//! [`validate_params`] checks them; a valid set becomes [`ActiveParams`] (what the GPU and the CPU
//! oracle read), an invalid one is rejected with a warning and the resource is restored to the
//! last valid values, so no NaN or unstable coefficient ever reaches a kernel.

use bevy::prelude::*;
use serde::{Deserialize, Serialize};
use std::f32::consts::PI;

use crate::sim::layout::{FRICTION_COULOMB, FRICTION_VISCOUS, FRICTION_VOELLMY, SimUniform};

/// Substeps per contact time: Δt is kept at or below t_c / this.
pub const STEPS_PER_CONTACT: f32 = 16.0;

/// Particle–particle contact coefficients (Eqs. 3–11).
#[derive(Resource, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Resource)]
pub struct DemParams {
    /// Spring stiffness k in N/m; valid 1 ..= 1e8.
    pub spring: f32,
    /// Damping μ in N·s/m, on the full relative velocity; valid 0 ..= 1e6.
    pub damping: f32,
    /// Shear α in N·s/m, on the tangential relative velocity; valid 0 ..= 1e6.
    pub shear: f32,
    /// Attraction β in N/m towards a touching neighbour ("gooey lumps"); valid 0 ..= 1e7.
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
#[reflect(Resource)]
pub struct TerrainContact {
    /// Normal restitution e; valid 0 ..< 1.
    pub restitution: f32,
    pub friction_law: FrictionLaw,
    /// Viscous friction rate in 1/s; valid 0 ..= 1e4.
    pub friction: f32,
    /// Coulomb coefficient μ = tan(friction angle); valid 0 ..= 10.
    pub coulomb_mu: f32,
    /// Voellmy turbulence ξ in m/s²; valid 1 ..= 1e5.
    pub voellmy_xi: f32,
    /// Attraction towards the surface in m/s² (Eq. 15); valid 0 ..= 1e3.
    pub attraction: f32,
    /// How far above contact the attraction reaches, in m; valid 0 ..= 100.
    pub attraction_range: f32,
}

/// Integration settings (§4).
#[derive(Resource, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Resource)]
pub struct SimSettings {
    /// Gravity in m/s²; each component within ±1000.
    pub gravity: Vec3,
    /// Requested substep Δt in s; valid 1e-6 ..= 0.1. Lowered to t_c/16 when the spring needs it.
    pub dt: f32,
    /// Upper bound on substeps in one frame (1 ..= 10 000); simulated time beyond it is dropped.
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
    pub range: &'static str,
}

fn check(field: &'static str, v: f32, lo: f32, hi: f32, range: &'static str) -> Result<(), InvalidParam> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(InvalidParam { field, value: v.to_string(), range })
    }
}

impl DemParams {
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check("DemParams.spring", self.spring, 1.0, 1e8, "1..=1e8 N/m")?;
        check("DemParams.damping", self.damping, 0.0, 1e6, "0..=1e6 N·s/m")?;
        check("DemParams.shear", self.shear, 0.0, 1e6, "0..=1e6 N·s/m")?;
        check("DemParams.attraction", self.attraction, 0.0, 1e7, "0..=1e7 N/m")
    }

    /// Contact time t_c = π·sqrt(m_eff/k) of two particles of mass `mass` (s).
    pub fn contact_time(&self, mass: f32) -> f32 {
        PI * (0.5 * mass / self.spring).sqrt()
    }
}

impl TerrainContact {
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check("TerrainContact.restitution", self.restitution, 0.0, 0.999, "0..1")?;
        check("TerrainContact.friction", self.friction, 0.0, 1e4, "0..=1e4 1/s")?;
        check("TerrainContact.coulomb_mu", self.coulomb_mu, 0.0, 10.0, "0..=10")?;
        check("TerrainContact.voellmy_xi", self.voellmy_xi, 1.0, 1e5, "1..=1e5 m/s²")?;
        check("TerrainContact.attraction", self.attraction, 0.0, 1e3, "0..=1e3 m/s²")?;
        check("TerrainContact.attraction_range", self.attraction_range, 0.0, 100.0, "0..=100 m")
    }
}

impl SimSettings {
    pub fn validate(&self) -> Result<(), InvalidParam> {
        for (field, g) in [
            ("SimSettings.gravity.x", self.gravity.x),
            ("SimSettings.gravity.y", self.gravity.y),
            ("SimSettings.gravity.z", self.gravity.z),
        ] {
            check(field, g, -1000.0, 1000.0, "-1000..=1000 m/s²")?;
        }
        check("SimSettings.dt", self.dt, 1e-6, 0.1, "1e-6..=0.1 s")?;
        if !(1..=10_000).contains(&self.max_substeps_per_frame) {
            return Err(InvalidParam {
                field: "SimSettings.max_substeps_per_frame",
                value: self.max_substeps_per_frame.to_string(),
                range: "1..=10000",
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
