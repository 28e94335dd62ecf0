//! The snow draw: raw pipelines per (target format, sample count), and per view a uniform, the
//! snow mask (from Bevy's `TextureCache`) and bind groups, made in `Prepare` as a component on
//! the view entity; one render pass per view after the opaque phase.

use std::collections::HashMap;

use bevy::core_pipeline::core_3d::CORE_3D_DEPTH_FORMAT;
use bevy::pbr::DistanceFog;
use bevy::prelude::*;
use bevy::render::camera::ExtractedCamera;
use bevy::render::diagnostic::RecordDiagnostics;
use bevy::render::render_resource::{StoreOp, TextureView};
use bevy::render::renderer::{RenderContext, RenderDevice, RenderQueue, ViewQuery};
use bevy::render::texture::TextureCache;
use bevy::render::view::{ExtractedView, ViewDepthTexture, ViewTarget};
use bytemuck::bytes_of;

use super::view::SnowView;
use super::{SnowLighting, SnowRendering};
use crate::compute::{PipelinesCreated, counting_pipelines, uniform_buffer};
use crate::mesher::GpuSurfaceState;
use crate::mesher::gpu::{GpuMesher, VERTEX_BYTES};
use crate::sim::GpuSimState;

/// The draws' shared part: the view uniform, lighting and fog, and the particle layout.
pub const SNOW_WGSL: &str = concat!(include_str!("../sim/particle.wgsl"), "\n", include_str!("snow.wgsl"));
pub const SPRITES_WGSL: &str = include_str!("sprites.wgsl");
pub const SURFACE_WGSL: &str = include_str!("surface.wgsl");

/// Format of the snow mask the draws write beside colour: world normal × ½ + ½, alpha 1 on snow.
pub const SNOW_MASK_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;

struct Pipelines {
    sprites: wgpu::RenderPipeline,
    surface: wgpu::RenderPipeline,
}

/// The snow draw pipelines per (target format, sample count), made when a view first needs them.
#[derive(Resource, Default)]
pub struct SnowPipelines(HashMap<(wgpu::TextureFormat, u32), Pipelines>);

/// The snow mask of one view (multisampled with a resolve target when the view is).
pub struct SnowMask {
    /// The mask drawn into (multisampled when the view is).
    pub view: TextureView,
    /// Its single-sample resolve target, when the view is multisampled.
    pub resolve: Option<TextureView>,
}

impl SnowMask {
    /// The single-sample mask, for post-processing.
    pub fn resolved(&self) -> &wgpu::TextureView {
        self.resolve.as_deref().unwrap_or(&self.view)
    }
}

/// A view's snow draw state (render world, on the view entity), brought up to date each frame
/// in `RenderSystems::PrepareBindGroups`: the view uniform, the mask and the bind groups.
#[derive(Component)]
pub struct SnowViewResources {
    key: (wgpu::TextureFormat, u32),
    uniform: wgpu::Buffer,
    surface: wgpu::BindGroup,
    /// Sprite bind group and the particle buffer it was made for.
    sprites: Option<(wgpu::BindGroup, wgpu::Buffer)>,
    /// This frame's snow mask.
    pub mask: SnowMask,
}

fn pipeline(
    device: &wgpu::Device,
    label: &str,
    parts: &[&str],
    format: wgpu::TextureFormat,
    samples: u32,
    buffers: &[wgpu::VertexBufferLayout],
    cull: Option<wgpu::Face>,
) -> wgpu::RenderPipeline {
    let module = device
        .create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(label), source: wgpu::ShaderSource::Wgsl(crate::compute::wgsl_source(parts).into()) });
    let targets = [
        Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL }),
        Some(wgpu::ColorTargetState { format: SNOW_MASK_FORMAT, blend: None, write_mask: wgpu::ColorWrites::ALL }),
    ];
    crate::compute::note_pipeline();
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(label),
        layout: None,
        vertex: wgpu::VertexState { module: &module, entry_point: Some("vertex"), compilation_options: Default::default(), buffers },
        primitive: wgpu::PrimitiveState { cull_mode: cull, ..Default::default() },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: CORE_3D_DEPTH_FORMAT,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::GreaterEqual),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: wgpu::MultisampleState { count: samples, ..Default::default() },
        fragment: Some(wgpu::FragmentState { module: &module, entry_point: Some("fragment"), compilation_options: Default::default(), targets: &targets }),
        multiview_mask: None,
        cache: None,
    })
}

fn make_pipelines(device: &wgpu::Device, format: wgpu::TextureFormat, samples: u32) -> Pipelines {
    let vertex = wgpu::VertexBufferLayout {
        array_stride: VERTEX_BYTES,
        step_mode: wgpu::VertexStepMode::Vertex,
        attributes: &wgpu::vertex_attr_array![0 => Float32x4, 1 => Float32x4],
    };
    Pipelines {
        sprites: pipeline(device, super::MODULES[0].0, super::MODULES[0].1, format, samples, &[], None),
        surface: pipeline(device, super::MODULES[1].0, super::MODULES[1].1, format, samples, &[vertex], Some(wgpu::Face::Back)),
    }
}

/// This frame's mask textures of a view, from the texture cache.
fn mask(device: &RenderDevice, textures: &mut TextureCache, size: UVec2, samples: u32) -> SnowMask {
    let mut texture = |samples: u32| {
        textures
            .get(
                device,
                wgpu::TextureDescriptor {
                    label: Some("snow mask"),
                    size: wgpu::Extent3d { width: size.x.max(1), height: size.y.max(1), depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: samples,
                    dimension: wgpu::TextureDimension::D2,
                    format: SNOW_MASK_FORMAT,
                    usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
                    view_formats: &[],
                },
            )
            .default_view
    };
    SnowMask { view: texture(samples), resolve: (samples > 1).then(|| texture(1)) }
}

/// What the snow draw needs of a view to prepare it.
type PreparedView<'a> = (
    Entity,
    &'a ExtractedView,
    &'a ExtractedCamera,
    &'a Msaa,
    &'a SnowRendering,
    Option<&'a DistanceFog>,
    Option<&'a super::SnowGlitter>,
    Option<&'a mut SnowViewResources>,
);

/// Brings each snow view's uniform, mask and bind groups up to date (made on a view's first
/// frame, or when its format, sample count or the particle buffer change).
#[allow(clippy::too_many_arguments)]
pub fn prepare_snow_views(
    mut commands: Commands,
    mut views: Query<PreparedView>,
    sim: Res<GpuSimState>,
    lighting: Res<SnowLighting>,
    mut pipelines: ResMut<SnowPipelines>,
    mut created: ResMut<PipelinesCreated>,
    mut textures: ResMut<TextureCache>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    let wgpu_device = device.wgpu_device();
    for (entity, extracted, camera, msaa, settings, fog, glitter, resources) in &mut views {
        let key = (extracted.target_format, msaa.samples());
        let pipelines = pipelines.0.entry(key).or_insert_with(|| {
            let (made, n) = counting_pipelines(|| make_pipelines(wgpu_device, key.0, key.1));
            created.0 += n;
            made
        });
        let u = view_uniform(extracted, camera, settings, fog, glitter, &lighting);
        let size = camera.physical_target_size.unwrap_or(UVec2::ONE);
        let mask = mask(&device, &mut textures, size, key.1);
        let particles = sim.sim.as_ref().map(|s| &s.particles);
        let sprites = |uniform: &wgpu::Buffer| {
            particles.map(|particles| {
                let group = wgpu_device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("snow sprites"),
                    layout: &pipelines.sprites.get_bind_group_layout(0),
                    entries: &[
                        wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() },
                        wgpu::BindGroupEntry { binding: 1, resource: particles.as_entire_binding() },
                    ],
                });
                (group, particles.clone())
            })
        };
        match resources {
            Some(mut res) if res.key == key => {
                queue.write_buffer(&res.uniform, 0, bytes_of(&u));
                if res.sprites.as_ref().map(|(_, b)| b) != particles {
                    res.sprites = sprites(&res.uniform);
                }
                res.mask = mask;
            }
            _ => {
                let uniform = uniform_buffer(wgpu_device, "snow view", &u);
                let surface = wgpu_device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("snow surface"),
                    layout: &pipelines.surface.get_bind_group_layout(0),
                    entries: &[wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }],
                });
                let sprites = sprites(&uniform);
                commands.entity(entity).insert(SnowViewResources { key, uniform, surface, sprites, mask });
            }
        }
    }
}

fn view_uniform(
    extracted: &ExtractedView,
    camera: &ExtractedCamera,
    settings: &SnowRendering,
    fog: Option<&DistanceFog>,
    glitter: Option<&super::SnowGlitter>,
    lighting: &SnowLighting,
) -> SnowView {
    let world_from_view = extracted.world_from_view.to_matrix();
    let view_from_world = world_from_view.inverse();
    let mut u = SnowView {
        clip_from_world: extracted.clip_from_view * view_from_world,
        view_from_world,
        clip_from_view: extracted.clip_from_view,
        world_from_view,
        camera_position: extracted.world_from_view.translation(),
        exposure: camera.exposure,
        light_direction: lighting.direction,
        sprite_scale: settings.sprite_scale,
        light_color: lighting.color,
        sprite_lift: settings.sprite_lift,
        ambient: lighting.ambient,
        sprite_color: LinearRgba::from(settings.sprite_color).to_vec4(),
        surface_color: LinearRgba::from(settings.surface_color).to_vec4(),
        sparkle_size: glitter.map_or(0.06, |g| g.size.max(1e-3)),
        tonemap_in_shader: (!camera.hdr) as u32,
        ..default()
    };
    u.set_fog(fog);
    u
}

/// What `draw_snow` reads of a view.
type DrawnView<'a> = (&'a ViewTarget, &'a ViewDepthTexture, &'a SnowRendering, &'a SnowViewResources);

pub fn draw_snow(
    view: ViewQuery<DrawnView>,
    sim: Res<GpuSimState>,
    surface: Option<Res<GpuSurfaceState>>,
    pipelines: Res<SnowPipelines>,
    mut ctx: RenderContext,
) {
    let (target, depth, settings, res) = view.into_inner();
    let Some(pipelines) = pipelines.0.get(&res.key) else { return };
    let mask = &res.mask;
    let diagnostics = ctx.diagnostic_recorder();
    let diagnostics = diagnostics.as_deref();
    // Two passes, so each is timed on its own: the surface clears the mask, the sprites add to it.
    for (name, clear_mask) in [("avalanche_surface", true), ("avalanche_sprites", false)] {
        let mask_attachment = wgpu::RenderPassColorAttachment {
            view: &mask.view,
            depth_slice: None,
            resolve_target: mask.resolve.as_deref(),
            ops: wgpu::Operations {
                load: if clear_mask { wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT) } else { wgpu::LoadOp::Load },
                store: wgpu::StoreOp::Store,
            },
        };
        let mut pass = ctx.command_encoder().begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some(name),
            color_attachments: &[Some(target.get_color_attachment()), Some(mask_attachment)],
            depth_stencil_attachment: Some(depth.get_attachment(StoreOp::Store)),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        let span = diagnostics.pass_span(&mut pass, name);
        if clear_mask {
            if settings.surface
                && let Some(mesher) = surface.as_ref().and_then(|s| s.mesher.as_ref())
            {
                pass.set_pipeline(&pipelines.surface);
                pass.set_bind_group(0, &res.surface, &[]);
                pass.set_vertex_buffer(0, mesher.vertices.slice(..));
                pass.draw_indirect(&mesher.state, GpuMesher::draw_args_offset());
            }
        } else if settings.sprites
            && sim.slots() > 0
            && let Some((group, _)) = &res.sprites
        {
            pass.set_pipeline(&pipelines.sprites);
            pass.set_bind_group(0, group, &[]);
            pass.draw(0..6, 0..sim.slots());
        }
        span.end(&mut pass);
    }
}
