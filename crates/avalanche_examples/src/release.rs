//! Release slabs sized by a particle count: the scenes' `--particles`, so that a benchmark names
//! how many particles it runs rather than how deep the snow lies.

use bevy::math::UVec3;
use bevy_avalanche::sim::SimConfig;
use bevy_avalanche::sim::spawn::{ReleaseError, ReleaseShape, ReleaseZone, release_particles};
use bevy_avalanche::terrain::TerrainPlanes;

/// The most particles a scene's `--particles` takes (8 Mi). Past a few Mi they no longer fit a
/// GPU's default bindings and go to the CPU path: `avalanche --headless --particles 8388608
/// --frames 3` peaked at 7.3 GB resident there. Far more would only exhaust the memory.
pub const MAX_PARTICLES: u32 = 1 << 23;

/// Particles `zone` lays on `planes` (0 where it lays none, or is not valid), counted without
/// laying them: asked to fit none, the spawner counts the columns' layers and names the count in
/// its refusal, so a count of a billion costs no memory.
pub fn released(zone: &ReleaseZone, planes: &TerrainPlanes) -> u64 {
    match release_particles(zone, planes, zone.radius, 0) {
        Err(ReleaseError::TooMany(count, _)) => count,
        _ => 0,
    }
}

/// Steps of the depth's search: each scales the depth by the count's miss (the count goes about
/// as the depth), and the nearest count wins.
const DEPTH_STEPS: usize = 8;

/// `zone` resized to lay about `particles` particles on `planes`. A rectangle first grows about
/// its centre, keeping its aspect, by up to `max_growth` along each side (1: the outline stays),
/// towards the count at the zone's own depth; then the depth is what lays the nearest count. A
/// column's layers are whole (`release_particles`), so the count moves in steps of the columns
/// that gain a layer: on flat ground a whole layer's, on a slope a few columns'. Other shapes keep
/// their outline. A zone that already lays the count comes back unchanged.
pub fn zone_for_particles(zone: &ReleaseZone, particles: u64, max_growth: f32, planes: &TerrainPlanes) -> ReleaseZone {
    let particles = particles.max(1);
    let mut sized = zone.clone();
    if let ReleaseShape::Rect { center, half_size } = zone.shape {
        let base = released(zone, planes).max(1);
        let growth = (particles as f32 / base as f32).sqrt().clamp(1.0, max_growth.max(1.0));
        sized.shape = ReleaseShape::Rect { center, half_size: half_size * growth };
    }
    let (mut best, mut depth) = ((u64::MAX, zone.depth), zone.depth);
    for _ in 0..DEPTH_STEPS {
        sized.depth = depth;
        let laid = released(&sized, planes);
        let miss = laid.abs_diff(particles);
        if miss < best.0 {
            best = (miss, depth);
        }
        if laid == 0 || miss == 0 {
            break;
        }
        depth *= particles as f32 / laid as f32;
    }
    sized.depth = best.1;
    sized
}

/// `config` with room for a release of `particles` (a quarter more and 1,024, at least
/// `config.capacity`) and its wrapped grid as tall as `zone`'s slab (in cells of 2r, a power of
/// two, at least `config.grid_dims.y`), so the slab does not fold onto itself in height.
pub fn config_for_release(config: SimConfig, zone: &ReleaseZone, particles: u32) -> SimConfig {
    let tall = ((zone.depth / (2.0 * zone.radius)).ceil() as u32).next_power_of_two().max(config.grid_dims.y);
    let capacity = particles.saturating_add(particles / 4 + 1024).max(config.capacity);
    SimConfig { capacity, grid_dims: UVec3 { y: tall, ..config.grid_dims }, ..config }
}
