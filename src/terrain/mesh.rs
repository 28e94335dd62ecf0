//! The visible terrain: chunked meshes in levels of detail, each with exactly the collision
//! planes' triangulation at full detail, and skirts that hide the cracks between levels.

use bevy::asset::RenderAssetUsages;
use bevy::mesh::{Indices, PrimitiveTopology};
use bevy::prelude::*;

use super::heightmap::Heightmap;
use super::texture::TEXTURE_METRES;

/// How the terrain is cut into chunks and levels of detail.
#[derive(Resource, Reflect, Clone, Debug, PartialEq)]
#[reflect(Resource)]
pub struct TerrainLod {
    /// Cells per chunk side.
    pub chunk_cells: u32,
    /// Camera distances (m, to a chunk's centre) where each coarser level takes over; level k
    /// samples every 2^k-th height. Empty: one full-detail level.
    pub distances: Vec<f32>,
}

impl Default for TerrainLod {
    fn default() -> Self {
        Self { chunk_cells: 64, distances: vec![140.0, 320.0] }
    }
}

/// The mesh of cells `[x0, x1) × [z0, z1)`, sampling every `step`-th height. Vertices sit on the
/// heightmap's samples; smooth normals, UVs in texture repeats, analytic tangents. A positive
/// `skirt` drops the border that far (m) to cover gaps against a coarser neighbour. Triangles with a
/// corner without data are left out (the mesh shows the hole); such vertices sit at the lowest
/// height so the bounds stay finite, and normals beside a hole use the vertex's own height.
pub fn chunk_mesh(map: &Heightmap, x0: u32, z0: u32, x1: u32, z1: u32, step: u32, skirt: f32) -> Mesh {
    let s = map.cell_size;
    let (w, d) = (map.width as i64, map.depth as i64);
    let lowest = map.height_range().0;
    let raw = |ix: i64, iz: i64| map.sample(ix.clamp(0, w - 1) as u32, iz.clamp(0, d - 1) as u32);
    let hole = |ix: u32, iz: u32| map.is_hole(ix, iz);
    let h = |ix: i64, iz: i64| {
        let v = raw(ix, iz);
        if v.is_nan() { lowest } else { v }
    };
    // A neighbour's height for the normal, or the centre's beside a hole.
    let hn = |ix: i64, iz: i64, centre: f32| {
        let v = raw(ix, iz);
        if v.is_nan() { centre } else { v }
    };
    let xs: Vec<u32> = (x0..x1).step_by(step as usize).chain([x1]).collect();
    let zs: Vec<u32> = (z0..z1).step_by(step as usize).chain([z1]).collect();
    let (nx, nz) = (xs.len() as u32, zs.len() as u32);
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut tangents = Vec::new();
    let mut uvs = Vec::new();
    let mut push = |ix: u32, iz: u32, drop: f32| {
        let (ix, iz) = (ix as i64, iz as i64);
        let c = h(ix, iz);
        let p = Vec3::new(map.origin.x + ix as f32 * s, c - drop, map.origin.y + iz as f32 * s);
        let dx = (hn(ix + 1, iz, c) - hn(ix - 1, iz, c)) / (2.0 * s);
        let dz = (hn(ix, iz + 1, c) - hn(ix, iz - 1, c)) / (2.0 * s);
        let n = Vec3::new(-dx, 1.0, -dz).normalize();
        let t = (Vec3::new(1.0, dx, 0.0) - n * n.dot(Vec3::new(1.0, dx, 0.0))).normalize();
        positions.push(p.to_array());
        normals.push(n.to_array());
        tangents.push(t.extend(-1.0).to_array());
        uvs.push([p.x / TEXTURE_METRES, p.z / TEXTURE_METRES]);
    };
    for &iz in &zs {
        for &ix in &xs {
            push(ix, iz, 0.0);
        }
    }
    let mut indices = Vec::new();
    for j in 0..nz - 1 {
        for i in 0..nx - 1 {
            let i00 = j * nx + i;
            let (i10, i01, i11) = (i00 + 1, i00 + nx, i00 + nx + 1);
            // Counter-clockwise seen from above; the diagonal runs from (0,0) to (1,1).
            let (a, b) = ((xs[i as usize], zs[j as usize]), (xs[i as usize + 1], zs[j as usize + 1]));
            let (c00, c11) = (hole(a.0, a.1), hole(b.0, b.1));
            if !(c00 || c11 || hole(b.0, a.1)) {
                indices.extend_from_slice(&[i00, i11, i10]);
            }
            if !(c00 || c11 || hole(a.0, b.1)) {
                indices.extend_from_slice(&[i00, i01, i11]);
            }
        }
    }
    if skirt > 0.0 {
        // The border ring in order, each vertex dropped, joined to the border by a quad strip.
        let ring: Vec<u32> = (0..nx)
            .chain((1..nz).map(|j| j * nx + nx - 1))
            .chain((0..nx - 1).rev().map(|i| (nz - 1) * nx + i))
            .chain((1..nz - 1).rev().map(|j| j * nx))
            .collect();
        let base = nx * nz;
        for &v in &ring {
            let (ix, iz) = (xs[(v % nx) as usize], zs[(v / nx) as usize]);
            push(ix, iz, skirt);
        }
        let k = ring.len() as u32;
        for r in 0..k {
            let (a, b) = (ring[r as usize], ring[((r + 1) % k) as usize]);
            let (da, db) = (base + r, base + (r + 1) % k);
            let at = |v: u32| (xs[(v % nx) as usize], zs[(v / nx) as usize]);
            let (pa, pb) = (at(a), at(b));
            if hole(pa.0, pa.1) || hole(pb.0, pb.1) {
                continue;
            }
            // Facing outwards, away from the chunk.
            indices.extend_from_slice(&[a, b, da, b, db, da]);
        }
    }
    Mesh::new(PrimitiveTopology::TriangleList, RenderAssetUsages::default())
        .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
        .with_inserted_attribute(Mesh::ATTRIBUTE_NORMAL, normals)
        .with_inserted_attribute(Mesh::ATTRIBUTE_UV_0, uvs)
        .with_inserted_attribute(Mesh::ATTRIBUTE_TANGENT, tangents)
        .with_inserted_indices(Indices::U32(indices))
}

/// The whole map at full detail in one mesh.
pub fn terrain_mesh(map: &Heightmap) -> Mesh {
    chunk_mesh(map, 0, 0, map.width - 1, map.depth - 1, 1, 0.0)
}

/// One chunk level: its cell range, step and visibility band.
#[derive(Clone, Debug, PartialEq)]
pub struct ChunkLevel {
    /// First and one-past-last cell (x, z) of the chunk.
    pub cells: (UVec2, UVec2),
    /// Cells per mesh quad.
    pub step: u32,
    /// Camera distances (m) over which this level is shown, or `None` when it always is.
    pub range: Option<(f32, f32)>,
}

/// Every chunk level of a map, chunk by chunk.
pub fn chunk_levels(map: &Heightmap, lod: &TerrainLod) -> Vec<ChunkLevel> {
    let cells = UVec2::new(map.width - 1, map.depth - 1);
    let c = lod.chunk_cells.max(1);
    let mut out = Vec::new();
    for z in (0..cells.y).step_by(c as usize) {
        for x in (0..cells.x).step_by(c as usize) {
            let (lo, hi) = (UVec2::new(x, z), (UVec2::new(x, z) + c).min(cells));
            let levels = lod.distances.len() + 1;
            for k in 0..levels {
                let start = if k == 0 { 0.0 } else { lod.distances[k - 1] };
                let end = lod.distances.get(k).copied().unwrap_or(f32::INFINITY);
                let range = (levels > 1).then_some((start, end));
                out.push(ChunkLevel { cells: (lo, hi), step: 1 << k, range });
            }
        }
    }
    out
}
