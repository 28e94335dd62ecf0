//! Render-world side of the surface: the mesher's GPU state, kept in step with
//! [`MesherSettings`] and the simulation's buffers in `Prepare`, and its pass in the
//! `RenderGraph` schedule after the simulation's substeps.

use bevy::prelude::*;
use bevy::render::diagnostic::RecordDiagnostics;
use bevy::render::renderer::{RenderContext, RenderDevice, RenderGraph, RenderQueue};
use bevy::render::{Extract, ExtractSchedule, Render, RenderApp, RenderStartup};

use super::MesherSettings;
use super::gpu::{GpuMesher, MesherKernels};
use crate::AvalancheRenderSystems;
use crate::compute::{PipelinesCreated, counting_pipelines};
use crate::sim::GpuSimState;
use crate::sim::spawn::{DEFAULT_DENSITY, slab_particle_mass};

/// Whether some view draws the surface this frame (render world). The drawing sets it during
/// extraction; the mesher builds and runs only while it holds.
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct SurfaceWanted(pub bool);

/// The surface's GPU state (render world): the mesher, bound to the simulation's buffers.
#[derive(Resource, Default)]
pub struct GpuSurfaceState {
    /// The marching-cubes mesher while the surface is enabled and wanted.
    pub mesher: Option<GpuMesher>,
    settings: Option<MesherSettings>,
    /// Sizes (dims, max triangles) the device refused, so they are not retried every frame.
    refused: Option<([u32; 3], u32)>,
    /// The [`GpuSimState::instance`] the mesher's bind groups belong to.
    bound_to: u64,
    /// The [`GpuSimState::generation`] the surface shows (`None`: re-mesh).
    meshed: Option<u64>,
}

pub(super) fn build(app: &mut App) {
    let Some(render_app) = app.get_sub_app_mut(RenderApp) else { return };
    crate::configure_render_sets(render_app);
    render_app
        .init_resource::<GpuSurfaceState>()
        .init_resource::<PipelinesCreated>()
        .init_resource::<SurfaceWanted>()
        .add_systems(RenderStartup, compile_kernels)
        .add_systems(ExtractSchedule, extract_settings)
        .add_systems(Render, prepare_surface.in_set(AvalancheRenderSystems::PrepareSurface))
        .add_systems(RenderGraph, run_surface.in_set(AvalancheRenderSystems::Surface));
}

/// The mesher's pipelines, compiled once at `RenderStartup` (render world).
#[derive(Resource)]
pub struct SurfaceKernels(pub MesherKernels);

/// Compiles the kernels for this render device (again after Bevy recreates it); without them the
/// surface is not drawn.
fn compile_kernels(mut commands: Commands, device: Res<RenderDevice>, created: Res<PipelinesCreated>, mut state: ResMut<GpuSurfaceState>) {
    // Whatever was made on a previous device is not used on this one.
    state.mesher = None;
    let (kernels, n) = counting_pipelines(|| MesherKernels::new(device.wgpu_device()));
    created.add(n);
    match kernels {
        Ok(kernels) => commands.insert_resource(SurfaceKernels(kernels)),
        Err(err) => {
            commands.remove_resource::<SurfaceKernels>();
            error!("snow surface disabled: {err}");
        }
    }
}

fn extract_settings(settings: Extract<Option<Res<MesherSettings>>>, mut state: ResMut<GpuSurfaceState>) {
    state.settings = settings.as_deref().copied();
}

/// Builds, rebuilds (new sizes, a new simulation) or drops the mesher.
fn prepare_surface(
    mut state: ResMut<GpuSurfaceState>,
    kernels: Option<Res<SurfaceKernels>>,
    created: Res<PipelinesCreated>,
    wanted: Res<SurfaceWanted>,
    sim: Res<GpuSimState>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    let state = &mut *state;
    let settings = state.settings.filter(|s| s.enabled && wanted.0);
    let (Some(settings), Some(gpu), Some(config), Some(kernels)) = (settings, sim.sim.as_ref(), sim.config(), kernels) else {
        state.mesher = None;
        return;
    };
    let uniform = settings.uniform(slab_particle_mass(config.max_radius, DEFAULT_DENSITY), config.max_radius);
    let sizes = (uniform.dims, uniform.max_triangles);
    match state.mesher.as_mut() {
        Some(m) if (m.uniform.dims, m.uniform.max_triangles) == sizes && state.bound_to == sim.instance() => {
            if m.uniform != uniform {
                m.write_uniform(&queue, uniform);
                state.meshed = None;
            }
        }
        _ if state.refused == Some(sizes) => state.mesher = None,
        _ => {
            let (made, n) = counting_pipelines(|| GpuMesher::with_kernels(device.wgpu_device(), &queue, &kernels.0, gpu, &gpu.particles, uniform));
            created.add(n);
            match made {
                Ok(m) => {
                    state.mesher = Some(m);
                    state.bound_to = sim.instance();
                    state.meshed = None;
                }
                Err(err) => {
                    error!("snow surface disabled: {err}; lower MesherSettings::dims or max_triangles");
                    state.mesher = None;
                    state.refused = Some(sizes);
                }
            }
        }
    }
}

/// Meshes the particles when they changed since the surface was last made.
fn run_surface(mut ctx: RenderContext, sim: Res<GpuSimState>, mut state: ResMut<GpuSurfaceState>) {
    let state = &mut *state;
    let Some(mesher) = &state.mesher else { return };
    if state.meshed == Some(sim.generation()) {
        return;
    }
    let diagnostics = ctx.diagnostic_recorder();
    let diagnostics = diagnostics.as_deref();
    let mut pass = ctx.command_encoder().begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("avalanche surface"), timestamp_writes: None });
    let span = diagnostics.pass_span(&mut pass, "avalanche_mesher");
    mesher.encode(&mut pass, sim.slots());
    span.end(&mut pass);
    state.meshed = Some(sim.generation());
}
