//! The visible terrain: a triangle mesh with exactly the collision planes' triangulation.

use bevy::asset::RenderAssetUsages;
use bevy::mesh::{Indices, PrimitiveTopology};
use bevy::prelude::*;
use rayon::prelude::*;

use super::heightmap::Heightmap;

/// Builds the terrain mesh: one vertex per sample, smooth normals, UVs in metres / 8.
pub fn terrain_mesh(map: &Heightmap) -> Mesh {
    let (w, d) = (map.width, map.depth);
    let s = map.cell_size;
    let h = |ix: i64, iz: i64| {
        map.sample(ix.clamp(0, w as i64 - 1) as u32, iz.clamp(0, d as i64 - 1) as u32)
    };
    let count = (w * d) as usize;
    let (positions, normals): (Vec<[f32; 3]>, Vec<[f32; 3]>) = (0..count)
        .into_par_iter()
        .map(|i| {
            let (ix, iz) = ((i as u32 % w) as i64, (i as u32 / w) as i64);
            let p = [map.origin.x + ix as f32 * s, h(ix, iz), map.origin.y + iz as f32 * s];
            let dx = (h(ix + 1, iz) - h(ix - 1, iz)) / (2.0 * s);
            let dz = (h(ix, iz + 1) - h(ix, iz - 1)) / (2.0 * s);
            (p, Vec3::new(-dx, 1.0, -dz).normalize().to_array())
        })
        .unzip();
    let uvs: Vec<[f32; 2]> = positions.iter().map(|p| [p[0] / 8.0, p[2] / 8.0]).collect();
    let mut indices = Vec::with_capacity(6 * ((w - 1) * (d - 1)) as usize);
    for iz in 0..d - 1 {
        for ix in 0..w - 1 {
            let i00 = iz * w + ix;
            let (i10, i01, i11) = (i00 + 1, i00 + w, i00 + w + 1);
            // Counter-clockwise seen from above; the diagonal runs from (0,0) to (1,1).
            indices.extend_from_slice(&[i00, i11, i10, i00, i01, i11]);
        }
    }
    Mesh::new(PrimitiveTopology::TriangleList, RenderAssetUsages::default())
        .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
        .with_inserted_attribute(Mesh::ATTRIBUTE_NORMAL, normals)
        .with_inserted_attribute(Mesh::ATTRIBUTE_UV_0, uvs)
        .with_inserted_indices(Indices::U32(indices))
}
