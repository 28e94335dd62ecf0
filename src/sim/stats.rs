//! Statistics of the particle set, from the CPU path directly or from an opt-in GPU readback.

use bevy::math::DVec3;
use bevy::prelude::*;

use super::layout::{Particle, StepCounters, ZoneRemovals};

/// Which path simulates.
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SimBackend {
    /// Not decided yet (before the first frame).
    #[default]
    Pending,
    /// The GPU pipeline in the render world.
    Gpu,
    /// The CPU oracle (chosen, or the fallback without compute shaders).
    Cpu,
    /// The CPU oracle after the GPU path failed (see [`super::fault`]), from the last readback.
    CpuAfterFault,
}

impl SimBackend {
    /// Whether the CPU path simulates.
    pub fn is_cpu(self) -> bool {
        matches!(self, Self::Cpu | Self::CpuAfterFault)
    }
}

/// Latest statistics. On the GPU path they update only while [`SimReadback::enabled`].
#[derive(Resource, Reflect, Clone, Debug, Default)]
#[reflect(Resource)]
pub struct SimStats {
    /// The path the statistics come from.
    pub backend: SimBackend,
    /// Slots the substeps cover (live particles and removed ones not yet overwritten).
    pub slots: u32,
    /// Particles released since the last reset.
    pub released: u64,
    /// Live particles: released less removed and baked (on the GPU path by the counters, read back
    /// every frame a few frames late; by the particles themselves while [`SimReadback`] is on).
    pub live: u32,
    /// Removed for leaving the terrain (its extent, or onto a NODATA hole).
    pub removed_outside: u32,
    /// Removed for a NaN or infinite state.
    pub removed_non_finite: u32,
    /// Baked into the deposit ([`super::deposit::SnowBaking`]).
    pub baked: u32,
    /// Release zones that released nothing (invalid, empty, or past the capacity).
    pub rejected_releases: u32,
    /// Mass-weighted centre of the live particles (m).
    pub centroid: Vec3,
    /// Mean speed of the live particles (m/s).
    pub mean_speed: f32,
    /// Largest speed of a live particle (m/s).
    pub max_speed: f32,
    /// Total kinetic energy ½·Σ m·|v|² (J).
    pub kinetic_energy: f32,
    /// Simulated time of the snapshot (s).
    pub sim_time: f32,
    /// Substeps simulated so far.
    pub substeps: u64,
}

impl SimStats {
    /// Fills the particle-derived fields from a snapshot.
    pub fn measure(&mut self, particles: &[Particle], counters: StepCounters) {
        self.slots = particles.len() as u32;
        self.removed_outside = counters.removed_outside;
        self.removed_non_finite = counters.removed_non_finite;
        self.baked = counters.baked;
        let (mut live, mut mass, mut moment, mut speed_sum, mut max_speed, mut ke) = (0u32, 0.0f64, DVec3::ZERO, 0.0f64, 0.0f32, 0.0f64);
        for p in particles.iter().filter(|p| p.is_alive()) {
            let (m, s) = (p.mass() as f64, p.velocity().length());
            live += 1;
            mass += m;
            moment += p.position().as_dvec3() * m;
            speed_sum += s as f64;
            max_speed = max_speed.max(s);
            ke += 0.5 * m * (s as f64).powi(2);
        }
        self.live = live;
        self.centroid = if mass > 0.0 { (moment / mass).as_vec3() } else { Vec3::ZERO };
        self.mean_speed = if live > 0 { (speed_sum / live as f64) as f32 } else { 0.0 };
        self.max_speed = max_speed;
        self.kinetic_energy = ke as f32;
    }
}

/// Opt-in copy of the GPU particles to the CPU, a frame or two late, never stalling a frame.
#[derive(Resource, Reflect, Clone, Copy, Debug)]
#[reflect(Resource)]
pub struct SimReadback {
    /// Copy the particles back at all.
    pub enabled: bool,
    /// Frames between copies (≥ 1).
    pub interval: u32,
}

impl Default for SimReadback {
    fn default() -> Self {
        Self { enabled: false, interval: 1 }
    }
}

/// The particles of the latest readback (or of the CPU path), every slot in grid order.
#[derive(Resource, Clone, Debug, Default)]
pub struct ParticleSnapshot {
    /// The particles, in slot order (removed ones included).
    pub particles: Vec<Particle>,
    /// Their tags ([`super::tags::ParticleTag`]), slot by slot (empty where none were kept).
    pub tags: Vec<u32>,
    /// Substep count when it was taken.
    pub substeps: u64,
    /// The removal counters then.
    pub counters: StepCounters,
    /// The zones' removals by place then ([`super::layout::zone_place`]).
    pub zone_removals: Vec<ZoneRemovals>,
}
