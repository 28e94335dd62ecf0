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

use crate::sim::layout::{
    CONTACT_GRANULAR, CONTACT_PAPER, FRICTION_COULOMB, FRICTION_SAMOSAT, FRICTION_VISCOUS, FRICTION_VOELLMY, SimUniform, TANGENTIAL_DAMPING,
};

/// Substeps per contact time: Δt is kept at or below t_c / this.
pub const STEPS_PER_CONTACT: f32 = 16.0;

/// The valid range and unit of one coefficient: what validation enforces and what the UI's
/// inspector offers (`suffix` is the unit as shown after a number).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValidRange {
    /// Smallest valid value.
    pub min: f32,
    /// Largest valid value.
    pub max: f32,
    /// The unit, as shown after a value (with its leading space).
    pub suffix: &'static str,
}

/// Every coefficient's [`ValidRange`], one definition for validation and the UI.
pub mod ranges {
    use super::ValidRange;
    const fn r(min: f32, max: f32, suffix: &'static str) -> ValidRange {
        ValidRange { min, max, suffix }
    }
    /// [`DemParams::spring`](super::DemParams::spring).
    pub const SPRING: ValidRange = r(1.0, 1e8, " N/m");
    /// [`DemParams::damping`](super::DemParams::damping).
    pub const DAMPING: ValidRange = r(0.0, 1e6, " N·s/m");
    /// [`DemParams::shear`](super::DemParams::shear).
    pub const SHEAR: ValidRange = r(0.0, 1e6, " N·s/m");
    /// [`DemParams::attraction`](super::DemParams::attraction).
    pub const ATTRACTION: ValidRange = r(0.0, 1e7, " N/m");
    /// [`DemParams::restitution`](super::DemParams::restitution).
    pub const PARTICLE_RESTITUTION: ValidRange = r(0.02, 1.0, "");
    /// [`DemParams::friction`](super::DemParams::friction).
    pub const PARTICLE_FRICTION: ValidRange = r(0.0, 10.0, "");
    /// [`DemParams::tangential_ratio`](super::DemParams::tangential_ratio).
    pub const TANGENTIAL_RATIO: ValidRange = r(0.01, 1.0, "");
    /// [`DemParams::rolling_friction`](super::DemParams::rolling_friction).
    pub const ROLLING_FRICTION: ValidRange = r(0.0, 10.0, "");
    /// [`TerrainContact::restitution`](super::TerrainContact::restitution).
    pub const RESTITUTION: ValidRange = r(0.0, 0.999, "");
    /// [`TerrainContact::friction`](super::TerrainContact::friction).
    pub const FRICTION: ValidRange = r(0.0, 1e4, " 1/s");
    /// [`TerrainContact::coulomb_mu`](super::TerrainContact::coulomb_mu).
    pub const COULOMB_MU: ValidRange = r(0.0, 10.0, "");
    /// [`TerrainContact::voellmy_xi`](super::TerrainContact::voellmy_xi).
    pub const VOELLMY_XI: ValidRange = r(1.0, 1e5, " m/s²");
    /// [`TerrainContact::attraction`](super::TerrainContact::attraction).
    pub const TERRAIN_ATTRACTION: ValidRange = r(0.0, 1e3, " m/s²");
    /// [`TerrainContact::attraction_range`](super::TerrainContact::attraction_range).
    pub const ATTRACTION_RANGE: ValidRange = r(0.0, 100.0, " m");
    /// [`TerrainContact::flow_density`](super::TerrainContact::flow_density).
    pub const FLOW_DENSITY: ValidRange = r(10.0, 1000.0, " kg/m³");
    /// [`TerrainContact::earth_pressure`](super::TerrainContact::earth_pressure).
    pub const EARTH_PRESSURE: ValidRange = r(0.0, 10.0, "");
    /// Each component of [`SimSettings::gravity`](super::SimSettings::gravity).
    pub const GRAVITY: ValidRange = r(-1000.0, 1000.0, " m/s²");
    /// [`SimSettings::dt`](super::SimSettings::dt).
    pub const DT: ValidRange = r(1e-6, 0.1, " s");
}

/// Which particle–particle contact law the kernels evaluate.
#[derive(Reflect, Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ContactModel {
    /// The paper's (Eqs. 3–11): spring k, viscous damping μ and shear α, attraction β. Viscous
    /// forces vanish at rest, so piles creep and never stop; kept for its lively look.
    Paper,
    /// Granular (Cundall–Strack, as LAMMPS `gran/hooke/history`): spring k with a dashpot set by
    /// the pair restitution, a tangential spring k_t = `tangential_ratio`·k on the accumulated
    /// sliding displacement of each contact, capped at the Coulomb limit `friction`·F_n, plus the
    /// attraction β as cohesion. Contacts stick below the limit, so piles come to rest. Particles
    /// spin under the tangential forces; rolling resistance `rolling_friction` (a torque of at
    /// most μ_r·r_eff·F_n per contact) stands for the grains' irregular shape, so heaps hold
    /// slopes that smooth spheres cannot.
    Granular,
}

fn paper_model() -> ContactModel {
    ContactModel::Paper
}
fn default_restitution() -> f32 {
    SnowPreset::DRY_ICY.dem.restitution
}
fn default_friction() -> f32 {
    SnowPreset::DRY_ICY.dem.friction
}
fn default_tangential_ratio() -> f32 {
    SnowPreset::DRY_ICY.dem.tangential_ratio
}
fn default_rolling_friction() -> f32 {
    SnowPreset::DRY_ICY.dem.rolling_friction
}

/// Particle–particle contact coefficients (Eqs. 3–11, or the granular law of `granular.md` §1).
#[derive(Resource, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "ui", derive(InspectorOptions))]
#[reflect(Resource)]
#[cfg_attr(feature = "ui", reflect(InspectorOptions))]
pub struct DemParams {
    /// The contact law; a file without it is read as the paper's (what files held before).
    #[serde(default = "paper_model")]
    pub model: ContactModel,
    /// Spring stiffness k in N/m (both laws); valid 1 ..= 1e8.
    #[cfg_attr(feature = "ui", inspector(min = ranges::SPRING.min, max = ranges::SPRING.max, suffix = ranges::SPRING.suffix))]
    pub spring: f32,
    /// Paper: damping μ in N·s/m, on the full relative velocity; valid 0 ..= 1e6.
    #[cfg_attr(feature = "ui", inspector(min = ranges::DAMPING.min, max = ranges::DAMPING.max, suffix = ranges::DAMPING.suffix))]
    pub damping: f32,
    /// Paper: shear α in N·s/m, on the tangential relative velocity; valid 0 ..= 1e6.
    #[cfg_attr(feature = "ui", inspector(min = ranges::SHEAR.min, max = ranges::SHEAR.max, suffix = ranges::SHEAR.suffix))]
    pub shear: f32,
    /// Attraction β in N/m towards a touching neighbour ("gooey lumps", cohesion; both laws);
    /// valid 0 ..= 1e7.
    #[cfg_attr(feature = "ui", inspector(min = ranges::ATTRACTION.min, max = ranges::ATTRACTION.max, suffix = ranges::ATTRACTION.suffix))]
    pub attraction: f32,
    /// Granular: normal restitution e of a head-on collision, which sets the normal dashpot
    /// η_n = 2ζ·sqrt(m_eff·k) (see [`DemParams::damping_ratio`]); valid 0.02 ..= 1.
    #[serde(default = "default_restitution")]
    #[cfg_attr(feature = "ui", inspector(min = ranges::PARTICLE_RESTITUTION.min, max = ranges::PARTICLE_RESTITUTION.max))]
    pub restitution: f32,
    /// Granular: Coulomb friction coefficient μ_p between particles; valid 0 ..= 10.
    #[serde(default = "default_friction")]
    #[cfg_attr(feature = "ui", inspector(min = ranges::PARTICLE_FRICTION.min, max = ranges::PARTICLE_FRICTION.max))]
    pub friction: f32,
    /// Granular: tangential to normal stiffness k_t/k (2/7 is usual); valid 0.01 ..= 1.
    #[serde(default = "default_tangential_ratio")]
    #[cfg_attr(feature = "ui", inspector(min = ranges::TANGENTIAL_RATIO.min, max = ranges::TANGENTIAL_RATIO.max))]
    pub tangential_ratio: f32,
    /// Granular: rolling resistance μ_r: each contact resists the particles' relative rolling
    /// with a torque of at most μ_r·r_eff·F_n (r_eff = r_a·r_b/(r_a + r_b)); the ground bears the
    /// weight likewise. 0 rolls freely; ≥ 2·`friction` never rolls. Valid 0 ..= 10.
    #[serde(default = "default_rolling_friction")]
    #[cfg_attr(feature = "ui", inspector(min = ranges::ROLLING_FRICTION.min, max = ranges::ROLLING_FRICTION.max))]
    pub rolling_friction: f32,
}

impl DemParams {
    /// The normal damping ratio ζ of the granular dashpot (η_n = 2ζ·sqrt(m_eff·k)) whose head-on
    /// collision rebounds with `restitution`. The dashpot never pulls (F_n ≥ 0), so a contact ends
    /// when the force reaches zero, before the overlap does; ζ is solved from that clamped
    /// restitution (Schwager & Pöschel 2007), not from −ln e/sqrt(π² + ln² e), which would
    /// rebound up to a third faster.
    pub fn damping_ratio(&self) -> f32 {
        let e = f64::from(self.restitution.clamp(ranges::PARTICLE_RESTITUTION.min, 1.0));
        // clamped_restitution falls monotonically from 1 at ζ = 0; bisect for e.
        let (mut lo, mut hi) = (0.0f64, MAX_DAMPING_RATIO);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if clamped_restitution(mid) > e { lo = mid } else { hi = mid }
        }
        (0.5 * (lo + hi)) as f32
    }
}

/// Upper end of the damping ratio's bisection: the lowest restitution allowed (0.02) needs
/// ζ ≈ 3.3 (the substep shrinks with ζ, see [`ActiveParams::stable_dt`]).
const MAX_DAMPING_RATIO: f64 = 4.0;

/// Restitution of a head-on collision under a linear spring and a dashpot with damping ratio ζ
/// that cannot pull: the contact ends at the time t* where k·δ + η·δ̇ = 0 (ω0 = 1 units).
pub fn clamped_restitution(zeta: f64) -> f64 {
    let z = zeta.max(0.0);
    if (z - 1.0).abs() < 1e-9 {
        return (-2.0f64).exp();
    }
    if z < 1.0 {
        let w = (1.0 - z * z).sqrt();
        let wt = std::f64::consts::PI - (2.0 * z * w).atan2(1.0 - 2.0 * z * z);
        -(-z * wt / w).exp() * (wt.cos() - z / w * wt.sin())
    } else {
        let w = (z * z - 1.0).sqrt();
        let wt = (2.0 * z * w / (2.0 * z * z - 1.0)).atanh();
        -(-z * wt / w).exp() * (wt.cosh() - z / w * wt.sinh())
    }
}

/// How much faster, and so how much more damped, the stiffest collective mode of a packing is
/// than one contact of the same spring: a face-centred cubic packing (12 neighbours, the densest)
/// oscillates at most at 2·ω₀ (its zone-boundary mode), ω₀ = sqrt(k/m_eff). A poured heap with
/// e = 0.05 was measured to go unstable between Δt 2.5 and 3.5 ms, where this factor puts the
/// bound at 1.5 ms.
pub const PACKING_MODE: f32 = 2.0;

/// Largest Δt (s) at which a spring of angular frequency `omega` (rad/s) and damping ratio
/// `zeta`, stiffened and damped [`PACKING_MODE`] times over, stays stable under the explicit
/// step: symplectic Euler with the dashpot on the old velocity has the bound
/// ω·Δt < 2·(sqrt(1 + ζ²) − ζ).
fn damped_step(omega: f32, zeta: f32) -> f32 {
    let z = PACKING_MODE * zeta;
    2.0 * ((1.0 + z * z).sqrt() - z) / (PACKING_MODE * omega)
}

/// Terrain friction law (model.md §5; the paper's is `Viscous`).
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum FrictionLaw {
    /// The paper's: tangential velocity decays at `friction` per second.
    #[default]
    Viscous,
    /// Coulomb: tangential impulse up to `coulomb_mu` × normal impulse, sticking below it.
    Coulomb,
    /// Voellmy, depth-averaged: every particle of the column (within the thickest flow depth of the
    /// 3 × 3 cells below it) decelerates by μ·g·cos θ + g·|u|²/(ξ·h) against the column's velocity
    /// u (its neighbourhood's mean), h from the flow depth field.
    Voellmy,
    /// samosAT (Sampl 2007; AvaFrame com1DFA's default), depth-averaged like `Voellmy`: per unit
    /// mass tan δ·(1 + R_s⁰/(R_s⁰ + R_s))·g·cos θ + u²/(h·((1/κ)·ln(h/R) + B)²), R_s = u²/(g·h·cos θ),
    /// tan δ = `coulomb_mu`, τ₀ = 0 and AvaFrame's R_s⁰ 0.222, κ 0.43, R 0.05 m, B 4.13; h ≥ R.
    SamosAt,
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
    /// The basal friction law (the coefficients below that it reads).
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
    /// Density of the flowing snow in kg/m³, which turns particle mass into flow depth (the
    /// Voellmy law's h); valid 10 ..= 1000.
    #[serde(default = "default_flow_density")]
    #[cfg_attr(feature = "ui", inspector(min = ranges::FLOW_DENSITY.min, max = ranges::FLOW_DENSITY.max, suffix = ranges::FLOW_DENSITY.suffix))]
    pub flow_density: f32,
    /// Earth pressure coefficient k of the depth-averaged laws (Voellmy, samosAT): every particle
    /// of a column is pushed down the flow depth's slope-tangential gradient at k·g·cos θ·|∇h|,
    /// the pressure gradient of a shallow flow, which a packing of spheres under a gentle surface
    /// does not feel through its contacts. 1 (the presets' value, and a preset file's when it
    /// leaves the field out) is the isotropic pressure com1DFA uses by default; 0 turns it off
    /// (the other laws never read it); valid 0 ..= 10.
    #[serde(default = "default_earth_pressure")]
    #[cfg_attr(feature = "ui", inspector(min = ranges::EARTH_PRESSURE.min, max = ranges::EARTH_PRESSURE.max, suffix = ranges::EARTH_PRESSURE.suffix))]
    pub earth_pressure: f32,
}

fn default_flow_density() -> f32 {
    crate::sim::spawn::DEFAULT_DENSITY
}

fn default_earth_pressure() -> f32 {
    1.0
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

/// A named set of coefficients; also an asset, read from `.ron` files by
/// [`crate::presets::SnowPresetLoader`].
#[derive(Asset, TypePath, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SnowPreset {
    /// The particle contacts.
    pub dem: DemParams,
    /// The terrain contact.
    pub terrain: TerrainContact,
}

impl SnowPreset {
    /// Dry, icy snow on the granular law: stiff, no cohesion, heaps stand at about 39° (μ_p 0.5,
    /// μ_r 0.4), slides on the terrain above 17° (Coulomb 0.3).
    pub const DRY_ICY: Self = Self {
        dem: DemParams {
            model: ContactModel::Granular,
            spring: 2.0e5,
            damping: 1.7e3,
            shear: 5.0e2,
            attraction: 0.0,
            restitution: 0.2,
            friction: 0.5,
            tangential_ratio: 2.0 / 7.0,
            rolling_friction: 0.4,
        },
        terrain: TerrainContact {
            restitution: 0.2,
            friction_law: FrictionLaw::Coulomb,
            friction: 0.3,
            coulomb_mu: 0.3,
            voellmy_xi: 2000.0,
            attraction: 0.5,
            attraction_range: 0.25,
            flow_density: 300.0,
            earth_pressure: 1.0,
        },
    };
    /// Wet, slushy snow on the granular law: soft, barely bouncing, cohesive; without the cohesion
    /// its contacts heap at about 40° (μ_p 0.6, μ_r 0.5), steeper with it.
    pub const WET_SLUSHY: Self = Self {
        dem: DemParams {
            model: ContactModel::Granular,
            spring: 5.0e4,
            damping: 2.3e3,
            shear: 1.5e3,
            attraction: 2.0e3,
            restitution: 0.05,
            friction: 0.6,
            tangential_ratio: 2.0 / 7.0,
            rolling_friction: 0.5,
        },
        terrain: TerrainContact {
            restitution: 0.05,
            friction_law: FrictionLaw::Coulomb,
            friction: 2.0,
            coulomb_mu: 0.5,
            voellmy_xi: 500.0,
            attraction: 2.0,
            attraction_range: 0.5,
            flow_density: 300.0,
            earth_pressure: 1.0,
        },
    };
    /// The paper's dry, icy snow: its contact law (viscous damping and shear) and viscous
    /// terrain friction. Lively and flowing; piles never quite stop.
    pub const PAPER: Self = Self {
        dem: DemParams { model: ContactModel::Paper, ..Self::DRY_ICY.dem },
        terrain: TerrainContact { friction_law: FrictionLaw::Viscous, coulomb_mu: 0.2, ..Self::DRY_ICY.terrain },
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
    /// The resource and field, `Type::field`.
    pub field: &'static str,
    /// The value given.
    pub value: String,
    /// The valid range, with its unit.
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
    /// Checks every coefficient against its range (NaN and ±∞ fail).
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check("DemParams.spring", self.spring, ranges::SPRING)?;
        check("DemParams.damping", self.damping, ranges::DAMPING)?;
        check("DemParams.shear", self.shear, ranges::SHEAR)?;
        check("DemParams.attraction", self.attraction, ranges::ATTRACTION)?;
        check("DemParams.restitution", self.restitution, ranges::PARTICLE_RESTITUTION)?;
        check("DemParams.friction", self.friction, ranges::PARTICLE_FRICTION)?;
        check("DemParams.tangential_ratio", self.tangential_ratio, ranges::TANGENTIAL_RATIO)?;
        check("DemParams.rolling_friction", self.rolling_friction, ranges::ROLLING_FRICTION)
    }

    /// Contact time t_c = π·sqrt(m_eff/k) of two particles of mass `mass` (s).
    pub fn contact_time(&self, mass: f32) -> f32 {
        PI * (0.5 * mass / self.spring).sqrt()
    }
}

impl TerrainContact {
    /// Checks every coefficient against its range (NaN and ±∞ fail).
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check("TerrainContact.restitution", self.restitution, ranges::RESTITUTION)?;
        check("TerrainContact.friction", self.friction, ranges::FRICTION)?;
        check("TerrainContact.coulomb_mu", self.coulomb_mu, ranges::COULOMB_MU)?;
        check("TerrainContact.voellmy_xi", self.voellmy_xi, ranges::VOELLMY_XI)?;
        check("TerrainContact.attraction", self.attraction, ranges::TERRAIN_ATTRACTION)?;
        check("TerrainContact.attraction_range", self.attraction_range, ranges::ATTRACTION_RANGE)?;
        check("TerrainContact.flow_density", self.flow_density, ranges::FLOW_DENSITY)?;
        check("TerrainContact.earth_pressure", self.earth_pressure, ranges::EARTH_PRESSURE)
    }
}

impl SimSettings {
    /// Checks every setting against its range (NaN and ±∞ fail).
    pub fn validate(&self) -> Result<(), InvalidParam> {
        for (field, g) in [("SimSettings.gravity.x", self.gravity.x), ("SimSettings.gravity.y", self.gravity.y), ("SimSettings.gravity.z", self.gravity.z)] {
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
    /// The particle contacts in force.
    pub dem: DemParams,
    /// The terrain contact in force.
    pub terrain: TerrainContact,
    /// The settings in force.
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
    pub fn try_new(dem: DemParams, terrain: TerrainContact, settings: SimSettings, min_mass: f32) -> Result<Self, InvalidParam> {
        dem.validate()?;
        terrain.validate()?;
        settings.validate()?;
        Ok(Self { dem, terrain, settings, min_mass })
    }

    /// The substep actually used: the requested Δt, lowered to t_c/16 when the spring is stiffer,
    /// and further where the dashpots need it. With the granular law a spinning sphere's contact
    /// point is lighter (1/m + r²/I = 3.5/m), so the tangential spring oscillates sqrt(3.5·k_t/k)
    /// times as fast as the normal one; the bound follows the faster of the two.
    ///
    /// The step is explicit (the dashpot acts on the substep's starting velocity), which keeps a
    /// spring of frequency ω and damping ratio ζ stable only while ω·Δt < 2·(sqrt(1 + ζ²) − ζ),
    /// and in a packing the stiffest collective mode is faster and more damped than one contact
    /// ([`PACKING_MODE`]). Without this bound a heap of low-restitution particles (e ≤ 0.1, ζ_t ≥ 2)
    /// shakes itself flat at the default Δt.
    pub fn stable_dt(&self) -> f32 {
        let dem = &self.dem;
        let omega = PI / dem.contact_time(self.min_mass);
        let (faster, dashpots) = match dem.model {
            ContactModel::Paper => {
                // Both of the paper's dashpots act on the tangential velocity.
                let zeta = (dem.damping + dem.shear) / (2.0 * (dem.spring * 0.5 * self.min_mass).sqrt());
                (1.0, damped_step(omega, zeta))
            }
            ContactModel::Granular => {
                let faster = (3.5 * dem.tangential_ratio).max(1.0).sqrt();
                let zeta_n = dem.damping_ratio();
                // η_t = TANGENTIAL_DAMPING·η_n on the contact point's 3.5-times-lighter mass and
                // k_t = tangential_ratio·k: ζ_t = TANGENTIAL_DAMPING·ζ_n·sqrt(3.5/tangential_ratio).
                let zeta_t = TANGENTIAL_DAMPING * zeta_n * (3.5 / dem.tangential_ratio).sqrt();
                let omega_t = (3.5 * dem.tangential_ratio).sqrt() * omega;
                (faster, damped_step(omega, zeta_n).min(damped_step(omega_t, zeta_t)))
            }
        };
        self.settings.dt.min(dem.contact_time(self.min_mass) / (STEPS_PER_CONTACT * faster)).min(dashpots)
    }

    /// Fills the coefficient part of the GPU uniform (grid, terrain and count are set by the caller).
    pub fn write_uniform(&self, u: &mut SimUniform) {
        u.spring = self.dem.spring;
        u.damping = self.dem.damping;
        u.shear = self.dem.shear;
        u.attraction = self.dem.attraction;
        u.contact_model = match self.dem.model {
            ContactModel::Paper => CONTACT_PAPER,
            ContactModel::Granular => CONTACT_GRANULAR,
        };
        u.damping_ratio = self.dem.damping_ratio();
        u.particle_friction = self.dem.friction;
        u.tangential_ratio = self.dem.tangential_ratio;
        u.rolling_friction = self.dem.rolling_friction;
        u.gravity = self.settings.gravity;
        u.dt = self.stable_dt();
        let t = &self.terrain;
        u.restitution = t.restitution;
        u.friction_law = match t.friction_law {
            FrictionLaw::Viscous => FRICTION_VISCOUS,
            FrictionLaw::Coulomb => FRICTION_COULOMB,
            FrictionLaw::Voellmy => FRICTION_VOELLMY,
            FrictionLaw::SamosAt => FRICTION_SAMOSAT,
        };
        u.friction = t.friction;
        u.coulomb_mu = t.coulomb_mu;
        u.voellmy_xi = t.voellmy_xi;
        u.terrain_attraction = t.attraction;
        u.attraction_range = t.attraction_range;
        u.flow_density = t.flow_density;
        u.earth_pressure = t.earth_pressure;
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
                    "Δt {} s exceeds the stable substep for k = {} N/m and e = {}; using {} s",
                    next.settings.dt,
                    next.dem.spring,
                    next.dem.restitution,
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
