//! The bodies of one frame as both simulation paths read them: GPU mirrors, their collision planes
//! and the column broad phase.

use bevy::math::{UVec2, Vec2, Vec3, Vec4};

use super::layout::{CouplingUniform, GpuBody, SHAPE_NONE};
use crate::terrain::TerrainPlanes;

/// Most broad-phase columns per axis.
pub const MAX_BROAD_DIMS: u32 = 256;

/// Bodies, planes and broad phase of one frame. Index `i` of `bodies` is the body's slot, the
/// index of its impulse sum. Invariant: `broad` lists every non-empty slot in each column its
/// bounding sphere (grown by the largest particle radius) overlaps.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BodyScene {
    pub uniform: CouplingUniform,
    pub bodies: Vec<GpuBody>,
    /// Local half-spaces `(n̂, d)` of the convex bodies.
    pub planes: Vec<Vec4>,
    /// Column ranges, then body indices (see [`CouplingUniform`]).
    pub broad: Vec<u32>,
}

impl BodyScene {
    /// Bins `bodies` into columns of about `cell` metres over the terrain's extent.
    pub fn build(bodies: Vec<GpuBody>, planes: Vec<Vec4>, terrain: &TerrainPlanes, max_radius: f32, cell: f32, quantum: f32) -> Self {
        let extent = terrain.cells.as_vec2() * terrain.cell_size;
        let cell = cell.max(extent.max_element() / MAX_BROAD_DIMS as f32).max(1e-3);
        let dims = (extent / cell).ceil().as_uvec2().clamp(UVec2::ONE, UVec2::splat(MAX_BROAD_DIMS));
        let origin = terrain.origin;
        let columns = (dims.x * dims.y) as usize;
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); columns];
        for (i, b) in bodies.iter().enumerate() {
            if b.shape == SHAPE_NONE {
                continue;
            }
            let reach = b.bound + max_radius;
            let lo = column(origin, cell, dims, Vec2::new(b.position.x, b.position.z) - reach);
            let hi = column(origin, cell, dims, Vec2::new(b.position.x, b.position.z) + reach);
            let (Some(lo), Some(hi)) = (lo, hi) else { continue };
            for z in lo.y..=hi.y {
                for x in lo.x..=hi.x {
                    lists[(z * dims.x + x) as usize].push(i as u32);
                }
            }
        }
        let mut broad = Vec::with_capacity(2 * columns + lists.iter().map(Vec::len).sum::<usize>());
        broad.resize(2 * columns, 0);
        for (c, list) in lists.iter().enumerate() {
            broad[2 * c] = broad.len() as u32;
            broad[2 * c + 1] = list.len() as u32;
            broad.extend_from_slice(list);
        }
        let uniform = CouplingUniform {
            broad_origin: origin.to_array(),
            broad_cell: cell,
            num_bodies: bodies.len() as u32,
            broad_dims: dims.to_array(),
            impulse_quantum: quantum,
            _pad: 0,
        };
        Self { uniform, bodies, planes, broad }
    }

    pub fn is_empty(&self) -> bool {
        self.uniform.num_bodies == 0
    }

    /// Body indices of the column under `p` (twin of `broad_range` in bodies.wgsl).
    pub fn candidates(&self, p: Vec3) -> &[u32] {
        let u = &self.uniform;
        if u.num_bodies == 0 {
            return &[];
        }
        let dims = UVec2::from_array(u.broad_dims);
        // Positions past the grid use its edge column: the bounding-sphere test rejects the rest.
        let Some(c) = column(Vec2::from_array(u.broad_origin), u.broad_cell, dims, Vec2::new(p.x, p.z)) else {
            return &[];
        };
        let c = (c.y * dims.x + c.x) as usize;
        let start = self.broad[2 * c] as usize;
        &self.broad[start..start + self.broad[2 * c + 1] as usize]
    }
}

/// The column holding `p`, clamped into the grid (`None` for non-finite input).
fn column(origin: Vec2, cell: f32, dims: UVec2, p: Vec2) -> Option<UVec2> {
    let f = ((p - origin) / cell).floor();
    if !f.is_finite() {
        return None;
    }
    Some(f.clamp(Vec2::ZERO, (dims - 1).as_vec2()).as_uvec2())
}
