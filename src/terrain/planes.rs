//! Collision planes (model.md §5): two per terrain cell, one per triangle, found in O(1) from x, z.

use std::sync::Arc;

use bevy::prelude::*;
use rayon::prelude::*;

use super::heightmap::Heightmap;

/// The terrain as collision planes, built once on the CPU and uploaded to the GPU.
///
/// Cell `(ix, iz)` spans `origin + (ix, iz)·cell_size` to the next corner. Its diagonal runs from
/// corner (0, 0) to (1, 1); with local fractions `tx, tz` the triangle is `0` when `tx >= tz`,
/// else `1`. `planes[2·(iz·cells.x + ix) + tri] = (n̂, d)`, unit normal `n̂` (y > 0) and
/// `d = n̂·e` for a point `e` on the triangle, so the signed distance of `c` is `n̂·c − d` (Eq. 13).
/// A triangle with a corner without data (NaN height) is a hole: its plane is all zeros (`n̂.y = 0`),
/// and it is not terrain.
#[derive(Resource, Clone, Debug)]
pub struct TerrainPlanes {
    pub origin: Vec2,
    pub cell_size: f32,
    pub cells: UVec2,
    pub planes: Arc<Vec<Vec4>>,
    /// Lowest and highest terrain height (m).
    pub height_range: (f32, f32),
    /// Bumped on every rebuild so the GPU copy knows to re-upload.
    pub generation: u64,
}

fn plane(normal_unnorm: Vec3, point: Vec3) -> Vec4 {
    let n = normal_unnorm.normalize();
    let p = n.extend(n.dot(point));
    if p.is_finite() { p } else { Vec4::ZERO }
}

impl TerrainPlanes {
    /// Builds the planes of a heightmap, rows in parallel.
    pub fn from_heightmap(map: &Heightmap, generation: u64) -> Self {
        let cells = UVec2::new(map.width - 1, map.depth - 1);
        let s = map.cell_size;
        let mut planes = vec![Vec4::ZERO; 2 * (cells.x * cells.y) as usize];
        planes.par_chunks_mut(2 * cells.x as usize).enumerate().for_each(|(iz, row)| {
            let iz = iz as u32;
            for ix in 0..cells.x {
                let h00 = map.sample(ix, iz);
                let h10 = map.sample(ix + 1, iz);
                let h01 = map.sample(ix, iz + 1);
                let h11 = map.sample(ix + 1, iz + 1);
                let corner = Vec3::new(map.origin.x + ix as f32 * s, h00, map.origin.y + iz as f32 * s);
                let i = 2 * ix as usize;
                row[i] = plane(Vec3::new(-(h10 - h00) / s, 1.0, -(h11 - h10) / s), corner);
                row[i + 1] = plane(Vec3::new(-(h11 - h01) / s, 1.0, -(h01 - h00) / s), corner);
            }
        });
        Self {
            origin: map.origin,
            cell_size: s,
            cells,
            planes: Arc::new(planes),
            height_range: map.height_range(),
            generation,
        }
    }

    /// World-space extent (x, z).
    pub fn size(&self) -> Vec2 {
        self.cells.as_vec2() * self.cell_size
    }

    /// Whether (x, z) lies within the terrain's extent (holes included).
    pub fn in_extent(&self, x: f32, z: f32) -> bool {
        let f = (Vec2::new(x, z) - self.origin) / self.cell_size;
        f.x >= 0.0 && f.y >= 0.0 && f.x < self.cells.x as f32 && f.y < self.cells.y as f32
    }

    /// Whether (x, z) lies over the terrain: within its extent and not over a hole (twin of
    /// `on_terrain` in terrain.wgsl).
    pub fn contains(&self, x: f32, z: f32) -> bool {
        self.plane_at(x, z).is_some()
    }

    /// The collision plane under (x, z), or `None` off the terrain or over a hole. Mirrors
    /// `terrain_plane` in `terrain.wgsl` operation for operation.
    pub fn plane_at(&self, x: f32, z: f32) -> Option<Vec4> {
        if !self.in_extent(x, z) {
            return None;
        }
        let fx = (x - self.origin.x) / self.cell_size;
        let fz = (z - self.origin.y) / self.cell_size;
        let ix = (fx.floor() as u32).min(self.cells.x - 1);
        let iz = (fz.floor() as u32).min(self.cells.y - 1);
        let tri = if fx - fx.floor() >= fz - fz.floor() { 0 } else { 1 };
        Some(self.planes[(2 * (iz * self.cells.x + ix) + tri) as usize]).filter(|p| p.y > 0.0)
    }

    /// Surface height under (x, z), or `None` off the terrain.
    pub fn height_at(&self, x: f32, z: f32) -> Option<f32> {
        self.plane_at(x, z).map(|p| (p.w - p.x * x - p.z * z) / p.y)
    }
}
