//! Particle tags: which release zone released each particle and when, kept on both paths (a u32
//! per slot that follows its particle through every reorder), and the per-zone counts they give.

use bevy::prelude::*;

use super::CpuBackend;
use super::layout::{Particle, ZONE_COUNTED, ZoneRemovals};
use super::stats::{ParticleSnapshot, SimBackend, SimStats};
use crate::compute::constants::TAG_ZONE_BITS;

/// What a particle's tag holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ParticleTag {
    /// The releasing zone's [`ZoneNumber`]; 0 for none (past the 65,535th zone).
    pub zone: u16,
    /// The simulated second of the release, modulo 65,536 s (about 18 h).
    pub released_s: u16,
}

impl ParticleTag {
    /// The tag word: the zone in the low `TAG_ZONE_BITS` (16) bits, the release second above
    /// (as the sprite shader reads it).
    pub const fn pack(self) -> u32 {
        self.zone as u32 | (self.released_s as u32) << TAG_ZONE_BITS
    }

    /// The tag a word holds (see [`ParticleTag::pack`]).
    pub const fn unpack(tag: u32) -> Self {
        Self { zone: (tag & ((1 << TAG_ZONE_BITS) - 1)) as u16, released_s: (tag >> TAG_ZONE_BITS) as u16 }
    }

    /// A simulated time (s) as a tag's second: whole seconds modulo 65,536 (0 for NaN or < 0).
    pub fn second(sim_time_s: f32) -> u16 {
        if sim_time_s.is_finite() && sim_time_s > 0.0 { (sim_time_s as u64 % 65_536) as u16 } else { 0 }
    }

    /// Whole seconds since the release at simulated time `sim_time_s`, exact for ages under
    /// 65,536 s (older ones wrap).
    pub fn age_s(self, sim_time_s: f32) -> u16 {
        Self::second(sim_time_s).wrapping_sub(self.released_s)
    }
}

/// The number a release zone's particles carry in their tags, given at its first release in
/// order from 1 (kept through resets; 0 once 65,535 zones have been numbered).
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq, Eq)]
#[reflect(Component)]
pub struct ZoneNumber(pub u16);

/// Counts for one numbered zone.
#[derive(Reflect, Clone, Copy, Debug, PartialEq, Eq)]
pub struct ZoneCounts {
    /// The zone (it may since have been despawned).
    pub zone: Entity,
    /// Particles it released since the last reset.
    pub released: u64,
    /// Its particles still live: on the CPU path every frame; on the GPU path from the particle
    /// readback ([`super::stats::SimReadback`]), so as late as it is and only while it is on.
    pub live: u32,
    /// Its particles removed, by cause, and baked since the last reset: on the CPU path every
    /// frame; on the GPU path from the counters read back every frame, a few frames late.
    /// Counted for zone numbers below [`ZONE_COUNTED`] (1,023 zones); later zones' show zero.
    pub removals: ZoneRemovals,
}

/// Counts per release zone, indexed by [`ZoneNumber`] − 1. Once the snow has come to rest,
/// a zone's `released` equals its `live` plus its removals.
#[derive(Resource, Reflect, Clone, Debug, Default, PartialEq)]
#[reflect(Resource)]
pub struct ZoneStats {
    /// Every numbered zone's counts, in number order.
    pub zones: Vec<ZoneCounts>,
    /// The substep count of the particles `live` was counted from.
    pub counted_at_substep: u64,
}

impl ZoneStats {
    /// The counts of `zone`, once it has released.
    pub fn get(&self, zone: Entity) -> Option<&ZoneCounts> {
        self.zones.iter().find(|c| c.zone == zone)
    }

    /// The number for `zone`'s first release (0 past the last one, with a warning).
    pub(crate) fn number(&mut self, zone: Entity) -> u16 {
        match u16::try_from(self.zones.len() + 1) {
            Ok(n) => {
                self.zones.push(ZoneCounts { zone, released: 0, live: 0, removals: ZoneRemovals::default() });
                n
            }
            Err(_) => {
                warn!("release zone {zone}: 65,535 zones are numbered already; its particles carry zone 0");
                0
            }
        }
    }

    /// Adds `particles` released by zone `number`.
    pub(crate) fn add_released(&mut self, number: u16, particles: u64) {
        if let Some(c) = (number as usize).checked_sub(1).and_then(|i| self.zones.get_mut(i)) {
            c.released += particles;
        }
    }

    /// Forgets the counts (a reset), keeping the numbers.
    pub(crate) fn reset(&mut self) {
        for c in &mut self.zones {
            (c.released, c.live, c.removals) = (0, 0, ZoneRemovals::default());
        }
    }

    /// Takes each zone's removals from the counts by place ([`super::layout::zone_place`]).
    pub(crate) fn set_removals(&mut self, places: &[ZoneRemovals]) {
        for (i, c) in self.zones.iter_mut().enumerate() {
            c.removals = places.get(i + 1).copied().filter(|_| i + 1 < ZONE_COUNTED as usize).unwrap_or_default();
        }
    }

    /// Counts each zone's live particles among `particles` tagged `tags` (slot by slot).
    pub fn count_live(&mut self, particles: &[Particle], tags: &[u32], substeps: u64) {
        for c in &mut self.zones {
            c.live = 0;
        }
        for (_, tag) in particles.iter().zip(tags).filter(|(p, _)| p.is_alive()) {
            let zone = ParticleTag::unpack(*tag).zone as usize;
            if let Some(c) = zone.checked_sub(1).and_then(|i| self.zones.get_mut(i)) {
                c.live += 1;
            }
        }
        self.counted_at_substep = substeps;
    }
}

/// Counts the zones' live particles: the CPU path's own every frame, the GPU path's from a fresh
/// readback.
pub(crate) fn count_zones(cpu: Option<Res<CpuBackend>>, snapshot: Res<ParticleSnapshot>, stats: Res<SimStats>, mut zones: ResMut<ZoneStats>) {
    if zones.zones.is_empty() {
        return;
    }
    match (&cpu, stats.backend) {
        (Some(cpu), _) => {
            zones.count_live(&cpu.particles, &cpu.tags, stats.substeps);
            zones.set_removals(cpu.zone_removals());
        }
        (None, SimBackend::Gpu) if snapshot.is_changed() && snapshot.tags.len() == snapshot.particles.len() => {
            zones.count_live(&snapshot.particles, &snapshot.tags, snapshot.substeps)
        }
        _ => {}
    }
}
