//! The surface field (Eq. 16) and its GPU constants.
//!
//! f(x) = Σ_p (m_p / M) · R / max(g_p, R/10) · w(g_p / h), over particles within one grid cell h
//! of x, g_p = |x − c_p|, w(q) = (1 − q²)² a window that takes Eq. 16's inverse-distance field
//! smoothly to zero at the neighbour-search range (the truncated 1/g tail would otherwise jump
//! as particles cross cell borders). M and R are the mass and radius of a reference particle, so
//! f is dimensionless: an isolated reference particle reaches f ≈ 0.56 at one radius. Each term
//! is rounded to whole counts ([`FIELD_COUNTS`] a unit, 2¹⁶) and the counts summed as integers, so
//! the GPU, which splats each particle's terms with atomics, gets the same sum in any order.
//!
//! Internal, hidden from the documentation: the building blocks this crate's tests, benchmark and
//! scenario runner drive directly; not a stable API.

use bevy::math::{Vec3, Vec3A};
use bytemuck::{Pod, Zeroable};

use crate::compute::constants::{FIELD_COUNTS, MESHER_BRICK};
use crate::sim::cpu::for_each_row_piece;
use crate::sim::grid::SimGrid;
use crate::sim::layout::Particle;

/// Mesher constants (one uniform); twin of `MesherUniform` in field.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct MesherUniform {
    /// World position of sample (0, 0, 0) when the window is fixed (m).
    pub fixed_origin: Vec3,
    /// Voxel edge (m).
    pub voxel_size: f32,
    /// Voxels per axis.
    pub dims: [u32; 3],
    /// 1 to centre the window on the particles' bounding box each frame, 0 for `fixed_origin`.
    pub follow: u32,
    /// Iso level of the surface (dimensionless, see the module docs).
    pub iso: f32,
    /// 1 / M, the reference particle's inverse mass (1/kg).
    pub mass_scale: f32,
    /// R, the reference particle's radius (m).
    pub radius_ref: f32,
    /// Triangle capacity of the vertex buffer.
    pub max_triangles: u32,
}

impl MesherUniform {
    pub fn sample_dims(&self) -> [u32; 3] {
        self.dims.map(|d| d + 1)
    }
    /// Samples in the grid; only meaningful once [`MesherUniform::fits_u32`] holds.
    pub fn num_samples(&self) -> u32 {
        self.sample_dims().iter().product()
    }
    pub fn num_voxels(&self) -> u32 {
        self.dims.iter().product()
    }
    /// Bricks of [`MESHER_BRICK`]³ samples over the sample grid, per axis.
    pub fn brick_dims(&self) -> [u32; 3] {
        self.sample_dims().map(|d| d.div_ceil(MESHER_BRICK))
    }
    /// Bricks over the sample grid.
    pub fn num_bricks(&self) -> u32 {
        self.brick_dims().iter().product()
    }
    /// Whether sample and voxel counts fit the u32 indices the kernels use.
    pub fn fits_u32(&self) -> bool {
        self.sample_dims().iter().map(|&d| d as u64).product::<u64>() <= u32::MAX as u64
    }
}

/// The particles in grid order with their cell ranges: what the field reads (the simulation's
/// sorted arrays, on the GPU or the CPU).
pub struct GridView<'a> {
    pub grid: SimGrid,
    pub particles: &'a [Particle],
    /// Every cell's first sorted slot, then the live count (see `CpuSim::cell_start`).
    pub cell_start: &'a [u32],
}

impl GridView<'_> {
    /// The field at `x`: the counts of every particle within one grid cell of it, summed (the
    /// GPU splats the same terms, field.wgsl).
    pub fn field(&self, u: &MesherUniform, x: Vec3) -> f32 {
        let h = self.grid.cell_size;
        let xa = Vec3A::from(x);
        let mut counts = 0u32;
        for_each_row_piece(&self.grid, self.cell_start, x, h, |range| {
            for p in &self.particles[range] {
                let g = (xa - Vec3A::from_vec4(p.pos_radius)).length();
                if g < h {
                    counts = counts.wrapping_add(field_counts(field_term(u, g, p.vel_inv_mass.w, h)));
                }
            }
        });
        counts as f32 / FIELD_COUNTS
    }
}

/// A particle's term of the field at distance `g` (m) from it, support `h` (m); twin of
/// `field_term` in surface.wgsl.
pub fn field_term(u: &MesherUniform, g: f32, inv_mass: f32, h: f32) -> f32 {
    let q = g / h;
    let w = (1.0 - q * q) * (1.0 - q * q);
    u.mass_scale / inv_mass * u.radius_ref / g.max(0.1 * u.radius_ref) * w
}

/// The term in whole counts ([`FIELD_COUNTS`] a unit), rounded (twin of `field_counts` in
/// surface.wgsl).
pub fn field_counts(term: f32) -> u32 {
    (term * FIELD_COUNTS + 0.5) as u32
}
