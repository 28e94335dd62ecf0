//! The CPU reference mesher: the GPU passes' results, computed the same way in plain Rust.
//!
//! Internal, hidden from the documentation: the building blocks this crate's tests, benchmark and
//! scenario runner drive directly; not a stable API.

use bevy::math::{UVec3, Vec3, Vec4};
use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

use super::field::{GridView, MesherUniform};
use super::tables::{EDGES, case_tables, corner};
use crate::compute::constants::MESHER_BRICK;
use crate::sim::layout::Particle;

/// One surface vertex (32 bytes); twin of `SurfaceVertex` in generate.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SurfaceVertex {
    /// `xyz`: world position (m), `w`: 1.
    pub position: Vec4,
    /// `xyz`: unit outward normal, `w`: 0.
    pub normal: Vec4,
}

/// Where the sample grid sits: the fixed origin, or centred on the live particles' bounding box
/// and snapped to whole voxels (so the surface does not swim as the window moves).
pub fn window_origin(u: &MesherUniform, particles: &[Particle]) -> Vec3 {
    if u.follow == 0 {
        return u.fixed_origin;
    }
    let (lo, hi) = particles
        .iter()
        .filter(|p| crate::sim::cpu::in_grid(p))
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| (lo.min(p.position()), hi.max(p.position())));
    if lo.x > hi.x {
        return u.fixed_origin;
    }
    let extent = UVec3::from_array(u.dims).as_vec3() * u.voxel_size;
    let corner = 0.5 * (lo + hi) - 0.5 * extent;
    (corner / u.voxel_size).floor() * u.voxel_size
}

/// Field samples at every voxel corner, x fastest.
pub fn sample_field(u: &MesherUniform, view: &GridView, origin: Vec3) -> Vec<f32> {
    let [sx, sy, _] = u.sample_dims();
    (0..u.num_samples())
        .into_par_iter()
        .map(|i| {
            let idx = Vec3::new((i % sx) as f32, (i / sx % sy) as f32, (i / (sx * sy)) as f32);
            view.field(u, origin + idx * u.voxel_size)
        })
        .collect()
}

/// The marching-cubes case of each voxel (bit c set when corner c is above the iso level).
pub fn classify(u: &MesherUniform, field: &[f32]) -> Vec<u8> {
    let [dx, dy, _] = u.dims;
    let [sx, sy, _] = u.sample_dims();
    (0..u.num_voxels())
        .into_par_iter()
        .map(|v| {
            let (x, y, z) = (v % dx, v / dx % dy, v / (dx * dy));
            (0..8u8).fold(0u8, |case, c| {
                let s = (x + (c & 1) as u32) + (y + (c >> 1 & 1) as u32) * sx + (z + (c >> 2 & 1) as u32) * sx * sy;
                case | (((field[s as usize] > u.iso) as u8) << c)
            })
        })
        .collect()
}

/// Field gradient at a sample by central differences (one-sided at the borders).
fn gradient(u: &MesherUniform, field: &[f32], s: [u32; 3]) -> Vec3 {
    let sd = u.sample_dims();
    let at = |p: [u32; 3]| field[(p[0] + p[1] * sd[0] + p[2] * sd[0] * sd[1]) as usize];
    let mut g = [0.0; 3];
    for k in 0..3 {
        let (mut lo, mut hi) = (s, s);
        lo[k] = s[k].saturating_sub(1);
        hi[k] = (s[k] + 1).min(sd[k] - 1);
        g[k] = (at(hi) - at(lo)) / ((hi[k] - lo[k]) as f32 * u.voxel_size);
    }
    Vec3::from_array(g)
}

/// Voxel coordinates in the GPU's output order: bricks of [`MESHER_BRICK`]³ voxels in brick order,
/// then voxel order (x fastest) within each brick.
pub fn voxel_order(u: &MesherUniform) -> impl Iterator<Item = [u32; 3]> + '_ {
    let [bx, by, bz] = u.brick_dims();
    let b = MESHER_BRICK;
    (0..bz).flat_map(move |z| (0..by).flat_map(move |y| (0..bx).map(move |x| [x, y, z]))).flat_map(move |[x, y, z]| {
        (0..b * b * b).map(move |j| [x * b + j % b, y * b + j / b % b, z * b + j / (b * b)]).filter(|v| v.iter().zip(&u.dims).all(|(c, d)| c < d))
    })
}

/// The surface as unindexed triangles in the GPU's order ([`voxel_order`]).
pub fn mesh(u: &MesherUniform, view: &GridView) -> Vec<SurfaceVertex> {
    let origin = window_origin(u, view.particles);
    let field = sample_field(u, view, origin);
    let cases = classify(u, &field);
    let tables = case_tables();
    let [dx, dy, _] = u.dims;
    let mut out = Vec::new();
    for base in voxel_order(u) {
        let case = cases[(base[0] + base[1] * dx + base[2] * dx * dy) as usize];
        for &e in tables.triangles(case) {
            if out.len() as u32 >= 3 * u.max_triangles {
                return out;
            }
            out.push(edge_vertex(u, &field, origin, base, e as usize));
        }
    }
    out
}

/// The vertex on voxel edge `e`, interpolated from its lower corner (twin of `edge_vertex` in
/// generate.wgsl).
pub fn edge_vertex(u: &MesherUniform, field: &[f32], origin: Vec3, base: [u32; 3], e: usize) -> SurfaceVertex {
    let sd = u.sample_dims();
    let (a, b) = EDGES[e];
    let sample = |c: u8| {
        let p = corner(c);
        [base[0] + p[0] as u32, base[1] + p[1] as u32, base[2] + p[2] as u32]
    };
    let (sa, sb) = (sample(a), sample(b));
    let index = |s: [u32; 3]| (s[0] + s[1] * sd[0] + s[2] * sd[0] * sd[1]) as usize;
    let (fa, fb) = (field[index(sa)], field[index(sb)]);
    let t = ((u.iso - fa) / (fb - fa)).clamp(0.0, 1.0);
    let pa = UVec3::from_array(sa).as_vec3();
    let pb = UVec3::from_array(sb).as_vec3();
    let position = origin + (pa + t * (pb - pa)) * u.voxel_size;
    let (ga, gb) = (gradient(u, field, sa), gradient(u, field, sb));
    let normal = -(ga + t * (gb - ga)).normalize_or(Vec3::Y);
    SurfaceVertex { position: position.extend(1.0), normal: normal.extend(0.0) }
}
