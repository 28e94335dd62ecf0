//! Baking on the CPU path: the rest clock and the deposit splat of bake.wgsl in plain Rust, and
//! the pass that folds resting particles into the deposit (twin of the GPU's bake pass).
//!
//! Internal, hidden from the documentation: the building blocks this crate's tests, benchmark and
//! scenario runner drive directly; not a stable API.

use bevy::math::{IVec2, Vec2, Vec3};

use super::cpu::{CpuSim, depth_cell, in_grid};
use super::layout::{CONTACT_GRANULAR, DEPTH_QUANTUM, Particle, REMOVAL_BAKED, SimUniform};
use crate::compute::constants::{BAKE_REACH, REST_HOLD};
use crate::terrain::TerrainPlanes;

/// A particle's volume in counts of [`DEPTH_QUANTUM`] m³: its mass over the flow density (twin of
/// `depth_counts` in common.wgsl).
#[inline]
pub fn depth_counts(u: &SimUniform, p: &Particle) -> u32 {
    (1.0 / (p.vel_inv_mass.w * u.flow_density * DEPTH_QUANTUM)).round() as u32
}

/// A particle's rest clock as its neighbours hold it (s): the least of its `own` and theirs, so a
/// touching group rests, and bakes, as one, but never more than [`REST_HOLD`] rest times behind
/// its own (twin of `held_rest` in integrate.wgsl).
#[inline]
pub fn held_rest(u: &SimUniform, own: f32, neighbours: f32) -> f32 {
    own.min(neighbours).max(own - REST_HOLD * u.bake_time)
}

/// How long a particle moving at `v` after a substep has been at rest (s), `rest` (held) before
/// it (twin of `rest_time` in integrate.wgsl).
#[inline]
pub fn rest_time(u: &SimUniform, rest: f32, v: Vec3) -> f32 {
    if v.dot(v) < u.bake_speed * u.bake_speed { rest + u.dt } else { 0.0 }
}

/// Footprint radius (m) on the deposit of a baked particle of radius `r`: at least its diameter
/// and 1.5 samples, at most [`BAKE_REACH`] samples (twin of `footprint` in bake.wgsl).
#[inline]
pub fn footprint(u: &SimUniform, r: f32) -> f32 {
    (2.0 * r).clamp(1.5 * u.terrain_cell, BAKE_REACH as f32 * u.terrain_cell)
}

/// Calls `add(sample, counts)` for the height samples (indices into the `(cells.x + 1)`-wide
/// sample grid) that a particle at `xz` with `counts` of volume adds to the deposit: those
/// within `radius` by a cone's weight (1 − d/radius), each its rounded share, the nearest the rest,
/// so the counts add up exactly; none over a hole (a NaN height in `heights`). Twin of
/// `bake_splat` in bake.wgsl.
pub fn bake_splat(u: &SimUniform, heights: &[f32], xz: Vec2, radius: f32, counts: u32, mut add: impl FnMut(usize, u32)) {
    let origin = Vec2::from_array(u.terrain_origin);
    let lo = ((xz - radius - origin) / u.terrain_cell).ceil().as_ivec2().max(IVec2::ZERO);
    let hi = ((xz + radius - origin) / u.terrain_cell).floor().as_ivec2().min(IVec2::new(u.terrain_dims[0] as i32, u.terrain_dims[1] as i32));
    let w = u.terrain_dims[0] as usize + 1;
    let index = |s: IVec2| s.y as usize * w + s.x as usize;
    let weight = |s: IVec2| {
        if heights[index(s)].is_nan() {
            return 0.0;
        }
        (1.0 - (origin + s.as_vec2() * u.terrain_cell).distance(xz) / radius).max(0.0)
    };
    let samples = || (lo.y..=hi.y).flat_map(move |z| (lo.x..=hi.x).map(move |x| IVec2::new(x, z)));
    let (mut total, mut best, mut best_w) = (0.0, None, 0.0);
    for s in samples() {
        let wt = weight(s);
        total += wt;
        if wt > best_w {
            (best, best_w) = (Some(s), wt);
        }
    }
    let Some(best) = best else { return };
    let n = counts as f32;
    let mut given = 0;
    for s in samples() {
        let c = ((n * weight(s) / total).round() as u32).min(counts - given);
        if s != best && c > 0 {
            add(index(s), c);
            given += c;
        }
    }
    add(index(best), counts - given);
}

impl CpuSim {
    /// The bake pass, after a frame's substeps (twin of bake.wgsl): every live particle at rest for
    /// `u.bake_time` is added to [`CpuSim::deposit`] and removed (counted in `counters.baked`),
    /// and the collision surface follows. Only with the granular law (whose history keeps the
    /// rest times) and `u.bake_time > 0`; returns how many baked.
    pub fn bake(&mut self, u: &SimUniform, planes: &TerrainPlanes) -> u32 {
        if !(u.bake_time > 0.0) || u.contact_model != CONTACT_GRANULAR || self.history.len() != self.particles.len() {
            return 0;
        }
        self.deposit.fit(planes);
        let mut baked_tags = Vec::new();
        for (i, (p, h)) in self.particles.iter_mut().zip(&self.history).enumerate() {
            if !in_grid(p) || h.rest < u.bake_time || depth_cell(u, p.position()).is_none() {
                continue;
            }
            let deposit = &mut self.deposit;
            bake_splat(u, &planes.heights, Vec2::new(p.position().x, p.position().z), footprint(u, p.radius()), depth_counts(u, p), |s, c| deposit.add(s, c));
            p.pos_radius.w = -p.pos_radius.w;
            baked_tags.push(self.tags.get(i).copied().unwrap_or(0));
        }
        if !baked_tags.is_empty() {
            // A list must not name a removed particle.
            self.lists.invalidate();
        }
        for &tag in &baked_tags {
            self.count_zone_removal(tag, REMOVAL_BAKED);
        }
        let baked = baked_tags.len() as u32;
        self.counters.baked += baked;
        baked
    }
}
