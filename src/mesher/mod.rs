//! The snow surface: marching cubes over the field of Eq. 16, on the GPU, with a CPU reference.

#[doc(hidden)]
pub mod cpu;
#[doc(hidden)]
pub mod field;
#[doc(hidden)]
pub mod gpu;
mod render_world;
#[doc(hidden)]
pub mod tables;

pub use render_world::{GpuSurfaceState, SurfaceWanted};

use bevy::prelude::*;

/// The surface: its settings, and in the render world its GPU state and pass
/// ([`crate::AvalancheRenderSystems::Surface`], after the substeps), whenever some view asks for
/// it through [`SurfaceWanted`] (the drawing does for a camera with `SnowRendering::surface`).
pub struct MesherPlugin;

impl Plugin for MesherPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<MesherSettings>().register_type::<MesherSettings>();
        render_world::build(app);
    }
}

/// Where the mesher's sample grid sits.
#[derive(Reflect, Clone, Copy, Debug, PartialEq)]
pub enum MesherWindow {
    /// Centred on the particles' bounding box each frame (computed on the GPU).
    Follow,
    /// Sample (0, 0, 0) at this world position (m).
    Fixed(Vec3),
}

/// Settings of the marching-cubes surface.
#[derive(Resource, Reflect, Clone, Copy, Debug, PartialEq)]
#[reflect(Resource)]
pub struct MesherSettings {
    /// Mesh the surface at all (it is also meshed only while a camera draws it).
    pub enabled: bool,
    /// Voxels per axis (each ≥ 1; 128³ by default).
    pub dims: UVec3,
    /// Voxel edge (m).
    pub voxel_size: f32,
    /// Iso level (dimensionless; an isolated particle's surface sits at its radius near 0.56).
    pub iso: f32,
    /// Where the sample grid sits.
    pub window: MesherWindow,
    /// Triangle capacity (32 bytes per vertex, 96 per triangle).
    pub max_triangles: u32,
}

impl Default for MesherSettings {
    fn default() -> Self {
        Self { enabled: true, dims: UVec3::splat(128), voxel_size: 1.0, iso: 0.5, window: MesherWindow::Follow, max_triangles: 1 << 20 }
    }
}

impl MesherSettings {
    /// The GPU constants for particles whose reference has mass `mass` (kg) and radius `radius` (m).
    pub fn uniform(&self, mass: f32, radius: f32) -> field::MesherUniform {
        let (follow, fixed_origin) = match self.window {
            MesherWindow::Follow => (1, Vec3::ZERO),
            MesherWindow::Fixed(o) => (0, o),
        };
        field::MesherUniform {
            fixed_origin,
            voxel_size: self.voxel_size,
            dims: self.dims.max(UVec3::ONE).to_array(),
            follow,
            iso: self.iso,
            mass_scale: 1.0 / mass,
            radius_ref: radius,
            max_triangles: self.max_triangles,
        }
    }
}
