//! Collision planes (model.md §5): two per terrain cell, one per triangle, found in O(1) from x, z.

use std::sync::Arc;

use bevy::prelude::*;

use super::heightmap::Heightmap;

/// The terrain as collision planes, derived from the height samples on demand: both paths keep
/// only the heights (4 bytes a sample, so a 4096² DEM fits one default 128 MiB binding), and the
/// GPU's `triangle_under` and `triangle_plane` compute the same plane by the same operations.
///
/// Cell `(ix, iz)` spans `origin + (ix, iz)·cell_size` to the next corner. Its diagonal runs from
/// corner (0, 0) to (1, 1); with local fractions `tx, tz` the triangle is `0` when `tx >= tz`,
/// else `1`. Its plane is `(n̂, d)`, unit normal `n̂` (y > 0) and `d = n̂·e` for the cell's corner
/// `e`, so the signed distance of `c` is `n̂·c − d` (Eq. 13). A triangle with a corner without data
/// (NaN height) is a hole: no plane, not terrain.
#[derive(Resource, Clone, Debug)]
pub struct TerrainPlanes {
    /// World (x, z) of sample (0, 0) (m).
    pub origin: Vec2,
    /// Cell size (m).
    pub cell_size: f32,
    /// Cells along x and z.
    pub cells: UVec2,
    /// The heightmap's samples, `(cells.x + 1) × (cells.y + 1)`, row-major (NaN: no data).
    pub heights: Arc<Vec<f32>>,
    /// Lowest and highest terrain height (m).
    pub height_range: (f32, f32),
    /// Bumped on every rebuild so the GPU copy knows to re-upload.
    pub generation: u64,
}

impl TerrainPlanes {
    /// The planes of `map`, stamped with `generation`.
    pub fn from_heightmap(map: &Heightmap, generation: u64) -> Self {
        Self {
            origin: map.origin,
            cell_size: map.cell_size,
            cells: UVec2::new(map.width - 1, map.depth - 1),
            heights: Arc::new(map.heights.clone()),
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
    /// `is_terrain` of `triangle_plane` in terrain.wgsl).
    pub fn contains(&self, x: f32, z: f32) -> bool {
        self.plane_at(x, z).is_some()
    }

    /// The plane of triangle `tri` of cell `(ix, iz)`, or all zeros over a hole (twin of
    /// `cell_plane` in terrain.wgsl).
    pub fn plane(&self, ix: u32, iz: u32, tri: u32) -> Vec4 {
        let w = self.cells.x + 1;
        let h = |x: u32, z: u32| self.heights[(z * w + x) as usize];
        let (h00, h10, h01, h11) = (h(ix, iz), h(ix + 1, iz), h(ix, iz + 1), h(ix + 1, iz + 1));
        let s = self.cell_size;
        let normal = if tri == 0 { Vec3::new(-(h10 - h00) / s, 1.0, -(h11 - h10) / s) } else { Vec3::new(-(h11 - h01) / s, 1.0, -(h01 - h00) / s) };
        let corner = Vec3::new(self.origin.x + ix as f32 * s, h00, self.origin.y + iz as f32 * s);
        let n = normal.normalize();
        let p = n.extend(n.dot(corner));
        if p.is_finite() { p } else { Vec4::ZERO }
    }

    /// The collision plane under (x, z), or `None` off the terrain or over a hole. Mirrors
    /// `triangle_under` and `triangle_plane` in `terrain.wgsl` operation for operation.
    pub fn plane_at(&self, x: f32, z: f32) -> Option<Vec4> {
        self.triangle_at(x, z).and_then(|t| self.triangle_plane(t))
    }

    /// The triangle under (x, z) as (cell x, cell z, triangle), or `None` off the extent; two
    /// positions over one triangle have one plane ([`TerrainPlanes::triangle_plane`]).
    #[inline]
    pub fn triangle_at(&self, x: f32, z: f32) -> Option<[u32; 3]> {
        let (fx, fz) = ((x - self.origin.x) / self.cell_size, (z - self.origin.y) / self.cell_size);
        // As `in_extent`, from the same fractions.
        if !(fx >= 0.0 && fz >= 0.0 && fx < self.cells.x as f32 && fz < self.cells.y as f32) {
            return None;
        }
        // Within the extent fx, fz ≥ 0, where truncation is the floor (and no libm call).
        let (tx, tz) = (fx as u32, fz as u32);
        let (ix, iz) = (tx.min(self.cells.x - 1), tz.min(self.cells.y - 1));
        let tri = if fx - tx as f32 >= fz - tz as f32 { 0 } else { 1 };
        Some([ix, iz, tri])
    }

    /// The collision plane of a triangle of [`TerrainPlanes::triangle_at`], `None` over a hole
    /// (twin of `triangle_plane` in terrain.wgsl).
    #[inline]
    pub fn triangle_plane(&self, [ix, iz, tri]: [u32; 3]) -> Option<Vec4> {
        Some(self.plane(ix, iz, tri)).filter(|p| p.y > 0.0)
    }

    /// Surface height under (x, z), or `None` off the terrain.
    pub fn height_at(&self, x: f32, z: f32) -> Option<f32> {
        self.plane_at(x, z).map(|p| (p.w - p.x * x - p.z * z) / p.y)
    }
}

/// Planes of recently met triangles, for one task stepping particles in cell order: a direct
/// mapped table keyed by triangle, which the particles of one row of cells fill and those of the
/// rows above them (the same triangles) meet again. It gives exactly
/// [`TerrainPlanes::triangle_plane`]'s values. A plane from the heights costs about a hundred
/// instructions; in the benchmark's bed three lookups in four hit, and a lookup, its misses
/// included, averaged 77.
pub struct PlaneCache {
    /// Cells along x of the planes it serves.
    row: u32,
    /// Whether every triangle has a key below `u32::MAX` (else none is kept).
    keyed: bool,
    /// Each entry's triangle (`(iz·row + ix)·2 + tri`), `u32::MAX` for none.
    keys: Box<[u32; PLANE_CACHE]>,
    /// Each entry's plane as [`TerrainPlanes::plane`] gives it.
    planes: Box<[Vec4; PLANE_CACHE]>,
}

/// Entries of a [`PlaneCache`] (a power of two): rows of up to half as many cells fit whole.
const PLANE_CACHE: usize = 256;

impl PlaneCache {
    /// An empty cache for `planes` (and only them).
    pub fn new(planes: &TerrainPlanes) -> Self {
        let triangles = planes.cells.x as u64 * planes.cells.y as u64 * 2;
        Self { row: planes.cells.x, keyed: triangles < u32::MAX as u64, keys: Box::new([u32::MAX; PLANE_CACHE]), planes: Box::new([Vec4::ZERO; PLANE_CACHE]) }
    }

    /// [`TerrainPlanes::triangle_plane`] of the cache's `planes`, from the table where it holds
    /// the triangle.
    #[inline]
    pub fn triangle_plane(&mut self, planes: &TerrainPlanes, [ix, iz, tri]: [u32; 3]) -> Option<Vec4> {
        if !self.keyed {
            return planes.triangle_plane([ix, iz, tri]);
        }
        let key = (iz * self.row + ix) * 2 + tri;
        let e = key as usize & (PLANE_CACHE - 1);
        if self.keys[e] != key {
            self.keys[e] = key;
            self.planes[e] = planes.plane(ix, iz, tri);
        }
        Some(self.planes[e]).filter(|p| p.y > 0.0)
    }
}
