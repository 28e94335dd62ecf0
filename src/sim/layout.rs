//! GPU data layouts shared by the WGSL kernels and the CPU oracle.
//!
//! Each `#[repr(C)]` struct here has a WGSL twin in `gpu/common.wgsl`; the test
//! `layouts_match_wgsl` reflects the shader with naga and compares sizes and offsets.

use bevy::math::{Vec3, Vec4};
use bevy::reflect::Reflect;
use bytemuck::{Pod, Zeroable};

use crate::compute::constants::TAG_ZONE_BITS;
pub use crate::compute::constants::{
    CONTACT_GRANULAR, CONTACT_PAPER, CONTACT_SLOTS, DEPTH_QUANTUM, FRICTION_COULOMB, FRICTION_SAMOSAT, FRICTION_VISCOUS, FRICTION_VOELLMY, REMOVAL_BAKED,
    REMOVAL_NON_FINITE, REMOVAL_OUTSIDE, SAMOSAT_B, SAMOSAT_KAPPA, SAMOSAT_R, SAMOSAT_RS0, TANGENTIAL_DAMPING, ZONE_COUNTED,
};

/// One simulated snow particle: 32 bytes.
///
/// Invariants: a live particle has `radius > 0` and `inv_mass > 0`. A removed (or baked) particle
/// has `radius <= 0`; the sort puts it after the live ones, and a later release takes its slot.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Particle {
    /// `xyz`: centre in metres (world space), `w`: radius in metres.
    pub pos_radius: Vec4,
    /// `xyz`: velocity in m/s, `w`: inverse mass in 1/kg.
    pub vel_inv_mass: Vec4,
}

impl Particle {
    /// A live particle (radius m, mass kg).
    pub fn new(position: Vec3, velocity: Vec3, radius: f32, mass: f32) -> Self {
        Self { pos_radius: position.extend(radius), vel_inv_mass: velocity.extend(1.0 / mass) }
    }
    /// Centre (m).
    #[inline]
    pub fn position(&self) -> Vec3 {
        self.pos_radius.truncate()
    }
    /// Velocity (m/s).
    #[inline]
    pub fn velocity(&self) -> Vec3 {
        self.vel_inv_mass.truncate()
    }
    /// Radius (m); 0 once removed.
    #[inline]
    pub fn radius(&self) -> f32 {
        self.pos_radius.w
    }
    /// Mass (kg).
    #[inline]
    pub fn mass(&self) -> f32 {
        1.0 / self.vel_inv_mass.w
    }
    /// Whether the particle has not been removed.
    #[inline]
    pub fn is_alive(&self) -> bool {
        self.pos_radius.w > 0.0
    }
}

/// One remembered contact of the granular law: 16 bytes, [`CONTACT_SLOTS`] per particle.
///
/// A contact is remembered once, by its owner: the particle of the lower slot in the order of the
/// substep that wrote it. The partner reads the owner's entry and negates ξ, so both sides of a
/// contact carry the same history and its forces and torques stay equal and opposite (Newton's
/// third law, tangentially too); a particle's slots hold only the contacts it owns, about half
/// of them (6 of the 12 of a dense packing).
///
/// Invariant: `partner == 0` marks an empty entry, whose `xi` means nothing (the GPU step writes
/// only the id of the entries it leaves empty; a state read back has their ξ zeroed, as the CPU
/// path keeps it); otherwise `partner − 1` is the partner's slot in the particle order the entry
/// was written in (the order of the substep that wrote it), and higher than the owner's.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ContactSlot {
    /// The partner's slot + 1, or 0 for none.
    pub partner: u32,
    /// Accumulated tangential displacement ξ of this particle relative to the partner (m),
    /// in the tangent plane of the contact.
    pub xi: [f32; 3],
}

/// What the granular law carries from one substep to the next for one particle slot: its spin,
/// how long it has been at rest and its contacts (128 bytes). The paper's law keeps none of it.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ParticleHistory {
    /// Angular velocity ω (rad/s).
    pub spin: [f32; 3],
    /// Time (s) the particle has been slower than `SimUniform::bake_speed` without a break.
    pub rest: f32,
    /// The contacts it owns (see [`ContactSlot`]), filled from the front in the gather's order.
    pub contacts: [ContactSlot; CONTACT_SLOTS],
}

/// Per-frame simulation constants (one uniform buffer, 160 bytes). Built from the validated
/// authoring resources by [`crate::params::ActiveParams::write_uniform`]; never edited by hand.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SimUniform {
    /// Spring stiffness k (N/m).
    pub spring: f32,
    /// Damping μ (N·s/m).
    pub damping: f32,
    /// Shear α (N·s/m).
    pub shear: f32,
    /// Attraction β (N/m).
    pub attraction: f32,
    /// Gravity (m/s²).
    pub gravity: Vec3,
    /// Substep length Δt (s).
    pub dt: f32,
    /// Grid cells per axis, each a power of two ≥ 4.
    pub grid_dims: [u32; 3],
    /// `grid_dims.x * grid_dims.y * grid_dims.z`; also the sort key of a removed particle.
    pub num_cells: u32,
    /// World position (x, z) of the terrain's first height sample.
    pub terrain_origin: [f32; 2],
    /// Terrain cell size (m).
    pub terrain_cell: f32,
    /// Grid cell size s (m).
    pub cell_size: f32,
    /// Terrain cells along x and z.
    pub terrain_dims: [u32; 2],
    /// One of `FRICTION_*`.
    pub friction_law: u32,
    /// Particle slots in use (live and removed).
    pub num_particles: u32,
    /// Normal restitution e against the terrain, in [0, 1).
    pub restitution: f32,
    /// Viscous terrain friction (1/s).
    pub friction: f32,
    /// Coulomb friction coefficient (tan of the friction angle).
    pub coulomb_mu: f32,
    /// Voellmy turbulence ξ (m/s²).
    pub voellmy_xi: f32,
    /// Terrain attraction (m/s²), acting within `attraction_range` of the surface.
    pub terrain_attraction: f32,
    /// Range of the terrain attraction above a particle's contact distance (m).
    pub attraction_range: f32,
    /// One of `CONTACT_*`.
    pub contact_model: u32,
    /// Granular: normal damping ratio ζ (from the pair restitution).
    pub damping_ratio: f32,
    /// Granular: Coulomb coefficient μ_p between particles.
    pub particle_friction: f32,
    /// Granular: tangential to normal stiffness ratio k_t/k.
    pub tangential_ratio: f32,
    /// Density of the flowing snow (kg/m³): a particle's mass over it is its volume in the flow
    /// depth field.
    pub flow_density: f32,
    /// Granular: rolling resistance μ_r (dimensionless); the torque resisting rolling is at most
    /// μ_r·r_eff·F_n per contact.
    pub rolling_friction: f32,
    /// Baking (granular law): a particle slower than this (m/s) is at rest.
    pub bake_speed: f32,
    /// Baking: rest time (s) after which a particle is folded into the deposit; 0: no baking.
    pub bake_time: f32,
    /// Nonzero while the deposit may hold snow: the step reads it (set by the GPU path).
    pub deposit_laid: u32,
    /// Nonzero while resistance areas are laid: the depth-averaged laws read their
    /// coefficients (set by the GPU path).
    pub resistance_laid: u32,
    /// Earth pressure coefficient k of the depth-averaged laws (0: off).
    pub earth_pressure: f32,
    /// Padding: WGSL rounds the uniform up to a multiple of 16 bytes.
    pub _pad0: u32,
    /// Padding.
    pub _pad1: u32,
    /// Padding.
    pub _pad2: u32,
}

/// Counters the step and bake kernels increment atomically: the first four words of the
/// counters buffer, [`ZoneRemovals`] after them.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct StepCounters {
    /// Particles removed because they left the terrain: its extent, or onto a NODATA hole.
    pub removed_outside: u32,
    /// Particles removed because their state became NaN or infinite.
    pub removed_non_finite: u32,
    /// Particles folded into the deposit (baked).
    pub baked: u32,
    /// Padding to the WGSL layout.
    pub _pad: u32,
}

/// Removals of one release zone's particles by cause, as the counters buffer keeps them after
/// the [`StepCounters`]: zone number z in place z ([`zone_place`]). Twin of `count_zone_removal`
/// in zones.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable, Reflect)]
pub struct ZoneRemovals {
    /// Removed for leaving the terrain (its extent, or onto a NODATA hole).
    pub removed_outside: u32,
    /// Removed for a NaN or infinite state.
    pub removed_non_finite: u32,
    /// Baked into the deposit.
    pub baked: u32,
}

impl ZoneRemovals {
    /// Counts one removal for `cause` (a `REMOVAL_*` constant).
    pub fn add(&mut self, cause: u32) {
        match cause {
            REMOVAL_OUTSIDE => self.removed_outside += 1,
            REMOVAL_NON_FINITE => self.removed_non_finite += 1,
            _ => self.baked += 1,
        }
    }

    /// Particles removed for any cause.
    pub fn gone(&self) -> u64 {
        self.removed_outside as u64 + self.removed_non_finite as u64 + self.baked as u64
    }
}

/// The place of a tag's removals among the [`ZoneRemovals`]: its zone number, or 0 from
/// [`ZONE_COUNTED`] on.
pub fn zone_place(tag: u32) -> usize {
    let zone = tag & ((1 << TAG_ZONE_BITS) - 1);
    if zone < ZONE_COUNTED { zone as usize } else { 0 }
}

/// Bytes of the counters buffer: the step counters, then [`ZONE_COUNTED`] zones' removals.
pub const COUNTERS_BYTES: u64 = (std::mem::size_of::<StepCounters>() + ZONE_COUNTED as usize * std::mem::size_of::<ZoneRemovals>()) as u64;

impl StepCounters {
    /// Particles gone from the slots for any cause.
    pub fn gone(&self) -> u64 {
        self.removed_outside as u64 + self.removed_non_finite as u64 + self.baked as u64
    }
}

/// One blast of a frame on the GPU (32 bytes; twin of `Blast` in blast.wgsl): every live particle
/// within `radius` of `center` gains `impulse·(1 − d/radius)` N·s away from it (straight up at
/// the centre). Made from a validated [`crate::sim::trigger::SnowBlast`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Blast {
    /// Centre (m) and radius (m, > 0).
    pub center_radius: Vec4,
    /// Impulse at the centre (N·s, ≥ 0).
    pub impulse: f32,
    /// Padding to the WGSL layout.
    pub _pad: [u32; 3],
}
