//! Gameplay queries of the snow: its depth at any point of the terrain, and how deep entities are
//! buried.

use bevy::prelude::*;

use super::CpuBackend;
use super::cpu::{build_depth, depth_cell, depth_index, flow_depth};
use super::deposit::SnowDeposit;
use super::layout::{Particle, SimUniform};
use super::stats::ParticleSnapshot;
use crate::params::ActiveParams;
use crate::terrain::TerrainPlanes;

/// The snow over the terrain: the moving snow per terrain cell, from the particles (every frame on
/// the CPU path; on the GPU path from [`super::stats::SimReadback`]'s copies, so only while it is
/// on, and a frame or two behind the simulation), on top of the baked [`SnowDeposit`] (on the GPU
/// path a few frames behind). Never waits for the GPU.
///
/// Opt-in, as it costs a pass over the particles and the terrain's cells: insert it (or give an
/// entity a [`SnowBurial`], which inserts it) to have it kept.
#[derive(Resource, Clone, Debug, Default)]
pub struct SnowDepth {
    /// The terrain grid the field lies on (origin, cell, cells) and the density that turns mass
    /// into volume.
    uniform: SimUniform,
    /// Snow volume per cell, in counts of `DEPTH_QUANTUM` m³ (the flow depth field's).
    counts: Vec<u32>,
    /// Highest particle top (m) per cell; −∞ where there is none.
    tops: Vec<f32>,
    /// The baked snow under the moving snow.
    deposit: SnowDeposit,
    /// Substeps simulated when the particles were taken.
    pub substeps: u64,
}

impl SnowDepth {
    /// Vertical snow depth (m) at world (x, z): the deposit's there, plus the moving snow's
    /// volume over the 3 × 3 terrain cells around the point spread over their area (multiply by
    /// cos θ for the slope-normal flow thickness the depth-averaged friction laws use); 0 off the
    /// terrain or before any snow.
    pub fn at(&self, x: f32, z: f32) -> f32 {
        let baked = self.deposit.depth_at(x, z);
        if self.counts.is_empty() {
            return baked;
        }
        // The flow depth field's own read, vertical (cos θ = 1).
        baked + flow_depth(&self.uniform, &self.counts, Vec3::new(x, 0.0, z), 1.0)
    }

    /// Height (m) of the snow's highest point at world (x, z): the highest particle top over the
    /// 3 × 3 terrain cells around it, or the deposit's surface there where it is higher; `None`
    /// where there is no snow.
    pub fn surface(&self, x: f32, z: f32) -> Option<f32> {
        let moving = self.around(x, z).map(|k| self.tops[k]).filter(|t| t.is_finite()).reduce(f32::max);
        let baked = (self.deposit.depth_at(x, z) > 0.0).then(|| self.deposit.surface().and_then(|s| s.height_at(x, z))).flatten();
        moving.into_iter().chain(baked).reduce(f32::max)
    }

    /// Snow above a point (m): from its height up to the [`SnowDepth::surface`] there, 0 when the
    /// point is above the snow or there is none.
    pub fn above(&self, point: Vec3) -> f32 {
        self.surface(point.x, point.z).map_or(0.0, |top| (top - point.y).max(0.0))
    }

    /// The terrain cells of the 3 × 3 around world (x, z) that lie on the terrain.
    fn around(&self, x: f32, z: f32) -> impl Iterator<Item = usize> + '_ {
        let u = &self.uniform;
        let c = depth_cell(u, Vec3::new(x, 0.0, z)).filter(|_| !self.tops.is_empty());
        (-1..=1).flat_map(|dz| (-1..=1).map(move |dx| IVec2::new(dx, dz))).filter_map(move |o| c.and_then(|c| depth_index(u, c + o)))
    }

    /// Rebuilds the field from `particles` on the terrain `planes` over `deposit`.
    pub fn rebuild(&mut self, active: &ActiveParams, planes: &TerrainPlanes, deposit: &SnowDeposit, particles: &[Particle], substeps: u64) {
        self.deposit = if deposit.lies_on(planes) { deposit.clone() } else { SnowDeposit::default() };
        let mut u = SimUniform::default();
        active.write_uniform(&mut u);
        u.terrain_origin = planes.origin.to_array();
        u.terrain_cell = planes.cell_size;
        u.terrain_dims = planes.cells.to_array();
        self.uniform = u;
        let cells = (u.terrain_dims[0] * u.terrain_dims[1]) as usize;
        // build_depth clears only around particles: start from nothing.
        self.counts.clear();
        self.counts.resize(cells, 0);
        build_depth(&u, particles, &mut self.counts);
        self.tops.clear();
        self.tops.resize(cells, f32::NEG_INFINITY);
        for p in particles.iter().filter(|p| p.is_alive()) {
            if let Some(k) = depth_cell(&u, p.position()).and_then(|c| depth_index(&u, c)) {
                self.tops[k] = self.tops[k].max(p.position().y + p.radius());
            }
        }
        self.substeps = substeps;
    }
}

/// How deep an entity is buried: the snow above its origin ([`SnowDepth::above`]), kept up to
/// date with [`SnowDepth`]. Add it to the entities a game wants to know about.
#[derive(Component, Reflect, Clone, Copy, Debug, Default, PartialEq)]
#[reflect(Component)]
pub struct SnowBurial {
    /// Snow above the entity's origin (m).
    pub depth: f32,
}

/// Rebuilds [`SnowDepth`] from the CPU path's particles or a fresh GPU readback, then the
/// burial depths.
#[allow(clippy::too_many_arguments)]
pub(super) fn update_snow_depth(
    mut commands: Commands,
    depth: Option<ResMut<SnowDepth>>,
    cpu: Option<Res<CpuBackend>>,
    snapshot: Res<ParticleSnapshot>,
    stats: Res<super::stats::SimStats>,
    planes: Option<Res<TerrainPlanes>>,
    (active, deposit): (Res<ActiveParams>, Res<SnowDeposit>),
    (readback, mut warned): (Res<super::stats::SimReadback>, Local<bool>),
    mut buried: Query<(&GlobalTransform, &mut SnowBurial)>,
) {
    let Some(mut depth) = depth else {
        if !buried.is_empty() {
            commands.insert_resource(SnowDepth::default());
        }
        return;
    };
    if stats.backend == super::stats::SimBackend::Gpu && !readback.enabled && !*warned {
        warn!(
            "SnowDepth and SnowBurial read the moving snow from the particle readback on the GPU path: turn SimReadback on, or they see only the baked deposit"
        );
        *warned = true;
    }
    let Some(planes) = planes else { return };
    let fresh = depth.is_added() || planes.is_changed() || deposit.is_changed();
    match &cpu {
        Some(cpu) if fresh || cpu.is_changed() => depth.rebuild(&active, &planes, &deposit, &cpu.particles, stats.substeps),
        None if fresh || snapshot.is_changed() => depth.rebuild(&active, &planes, &deposit, &snapshot.particles, snapshot.substeps),
        _ => return,
    }
    for (transform, mut burial) in &mut buried {
        let d = depth.above(transform.translation());
        if burial.depth != d {
            burial.depth = d;
        }
    }
}
