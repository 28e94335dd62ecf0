//! Gameplay queries of the snow: its depth at any point of the terrain, and how deep entities are
//! buried.

use bevy::prelude::*;

use super::CpuBackend;
use super::cpu::build_depth;
use super::layout::{DEPTH_QUANTUM, Particle, SimUniform};
use super::stats::ParticleSnapshot;
use crate::params::ActiveParams;
use crate::terrain::TerrainPlanes;

/// The snow over the terrain, per terrain cell, from the particles: every frame on the CPU path;
/// on the GPU path from [`super::stats::SimReadback`]'s copies, so only while it is on, and a frame
/// or two behind the simulation. Never waits for the GPU.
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
    /// Substeps simulated when the particles were taken.
    pub substeps: u64,
}

impl SnowDepth {
    /// Vertical snow depth (m) at world (x, z): the snow's volume over the 3 × 3 terrain cells
    /// around the point, spread over their area (multiply by cos θ for the slope-normal flow
    /// thickness the depth-averaged friction laws use); 0 off the terrain or before any snow.
    pub fn at(&self, x: f32, z: f32) -> f32 {
        let volume: f32 = self.around(x, z).map(|k| self.counts[k] as f32).sum();
        volume * DEPTH_QUANTUM / (9.0 * self.uniform.terrain_cell * self.uniform.terrain_cell)
    }

    /// Height (m) of the snow's highest point over the 3 × 3 terrain cells around world (x, z), if
    /// any snow is there.
    pub fn surface(&self, x: f32, z: f32) -> Option<f32> {
        self.around(x, z).map(|k| self.tops[k]).filter(|t| t.is_finite()).reduce(f32::max)
    }

    /// Snow above a point (m): from its height up to the [`SnowDepth::surface`] there, 0 when the
    /// point is above the snow or there is none.
    pub fn above(&self, point: Vec3) -> f32 {
        self.surface(point.x, point.z).map_or(0.0, |top| (top - point.y).max(0.0))
    }

    fn cell(&self, x: f32, z: f32) -> Option<IVec2> {
        let u = &self.uniform;
        let f = (Vec2::new(x, z) - Vec2::from_array(u.terrain_origin)) / u.terrain_cell;
        (f.x >= 0.0 && f.y >= 0.0 && f.x < u.terrain_dims[0] as f32 && f.y < u.terrain_dims[1] as f32 && !self.counts.is_empty()).then(|| f.as_ivec2())
    }

    fn around(&self, x: f32, z: f32) -> impl Iterator<Item = usize> + '_ {
        let (w, d) = (self.uniform.terrain_dims[0] as i32, self.uniform.terrain_dims[1] as i32);
        let c = self.cell(x, z);
        (-1..=1)
            .flat_map(|dz| (-1..=1).map(move |dx| IVec2::new(dx, dz)))
            .filter_map(move |o| c.map(|c| c + o))
            .filter(move |c| c.x >= 0 && c.y >= 0 && c.x < w && c.y < d)
            .map(move |c| (c.y * w + c.x) as usize)
    }

    /// Rebuilds the field from `particles` on the terrain `planes`.
    pub fn rebuild(&mut self, active: &ActiveParams, planes: &TerrainPlanes, particles: &[Particle], substeps: u64) {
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
            if let Some(c) = self.cell(p.position().x, p.position().z) {
                let k = (c.y * u.terrain_dims[0] as i32 + c.x) as usize;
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
    active: Res<ActiveParams>,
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
        warn!("SnowDepth and SnowBurial are built from the particle readback on the GPU path: turn SimReadback on, or they stay as they are");
        *warned = true;
    }
    let Some(planes) = planes else { return };
    let fresh = depth.is_added();
    match &cpu {
        Some(cpu) if fresh || cpu.is_changed() || planes.is_changed() => depth.rebuild(&active, &planes, &cpu.particles, stats.substeps),
        None if fresh || snapshot.is_changed() || planes.is_changed() => depth.rebuild(&active, &planes, &snapshot.particles, snapshot.substeps),
        _ => return,
    }
    for (transform, mut burial) in &mut buried {
        let d = depth.above(transform.translation());
        if burial.depth != d {
            burial.depth = d;
        }
    }
}
