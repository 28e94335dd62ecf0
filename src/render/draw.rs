//! The snow draw: raw pipelines per (target format, sample count), a uniform per view, and one
//! render pass per view after the opaque phase.

use std::collections::HashMap;

use bevy::core_pipeline::core_3d::CORE_3D_DEPTH_FORMAT;
use bevy::pbr::DistanceFog;
use bevy::prelude::*;
use bevy::render::camera::ExtractedCamera;
use bevy::render::diagnostic::RecordDiagnostics;
use bevy::render::render_resource::StoreOp;
use bevy::render::renderer::{RenderContext, RenderQueue, ViewQuery};
use bevy::render::view::{ExtractedView, ViewDepthTexture, ViewTarget};
use bytemuck::bytes_of;

use super::view::SnowView;
use super::{SnowLighting, SnowRendering};
use crate::compute::uniform_buffer;
use crate::mesher::gpu::{GpuMesher, VERTEX_BYTES};
use crate::sim::GpuSimState;

pub const SNOW_WGSL: &str = include_str!("snow.wgsl");
pub const SPRITES_WGSL: &str = include_str!("sprites.wgsl");
pub const SURFACE_WGSL: &str = include_str!("surface.wgsl");

/// Format of the snow mask the draws write beside colour: world normal × ½ + ½, alpha 1 on snow.
pub const SNOW_MASK_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;

struct Pipelines {
    sprites: wgpu::RenderPipeline,
    surface: wgpu::RenderPipeline,
}

/// The snow mask of one view (multisampled with a resolve target when the view is).
pub struct SnowMask {
    pub size: UVec2,
    pub samples: u32,
    pub view: wgpu::TextureView,
    pub resolve: Option<wgpu::TextureView>,
}

impl SnowMask {
    /// The single-sample mask, for post-processing.
    pub fn resolved(&self) -> &wgpu::TextureView {
        self.resolve.as_ref().unwrap_or(&self.view)
    }
}

struct ViewResources {
    uniform: wgpu::Buffer,
    /// Sprite bind group and the particle buffer it was made for.
    sprites: Option<(wgpu::BindGroup, wgpu::Buffer)>,
    surface: wgpu::BindGroup,
    mask: Option<SnowMask>,
}

/// Render-world state of the snow draws, created on demand and reused frame to frame.
#[derive(Resource, Default)]
pub struct SnowDrawState {
    pipelines: HashMap<(wgpu::TextureFormat, u32), Pipelines>,
    views: HashMap<Entity, ViewResources>,
}

impl SnowDrawState {
    /// Keeps the per-view resources of the views `keep` accepts.
    pub fn retain_views(&mut self, keep: impl Fn(Entity) -> bool) {
        self.views.retain(|e, _| keep(*e));
    }

    /// The snow mask drawn for `view` this frame, if any.
    pub fn mask(&self, view: Entity) -> Option<&SnowMask> {
        self.views.get(&view).and_then(|v| v.mask.as_ref())
    }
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
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(label), source: wgpu::ShaderSource::Wgsl(parts.join("\n").into()) });
    let targets = [
        Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL }),
        Some(wgpu::ColorTargetState { format: SNOW_MASK_FORMAT, blend: None, write_mask: wgpu::ColorWrites::ALL }),
    ];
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

fn pipelines(device: &wgpu::Device, format: wgpu::TextureFormat, samples: u32) -> Pipelines {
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

fn mask(device: &wgpu::Device, size: UVec2, samples: u32) -> SnowMask {
    let texture = |samples: u32| {
        device
            .create_texture(&wgpu::TextureDescriptor {
                label: Some("snow mask"),
                size: wgpu::Extent3d { width: size.x.max(1), height: size.y.max(1), depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format: SNOW_MASK_FORMAT,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            })
            .create_view(&Default::default())
    };
    SnowMask { size, samples, view: texture(samples), resolve: (samples > 1).then(|| texture(1)) }
}

/// What `draw_snow` reads of a view.
type DrawnView<'a> = (
    &'a ExtractedView,
    &'a ExtractedCamera,
    &'a ViewTarget,
    &'a ViewDepthTexture,
    &'a Msaa,
    &'a SnowRendering,
    Option<&'a DistanceFog>,
    Option<&'a super::SnowGlitter>,
);

#[allow(clippy::too_many_arguments)]
pub fn draw_snow(
    view: ViewQuery<DrawnView>,
    sim: Res<GpuSimState>,
    lighting: Res<SnowLighting>,
    mut state: ResMut<SnowDrawState>,
    queue: Res<RenderQueue>,
    mut ctx: RenderContext,
) {
    let entity = view.entity();
    let (extracted, camera, target, depth, msaa, settings, fog, glitter) = view.into_inner();
    let Some(sim_gpu) = sim.sim.as_ref() else { return };
    let device = ctx.render_device().wgpu_device().clone();
    let format = extracted.target_format;
    let samples = msaa.samples();
    let state = &mut *state;
    let pipelines = state.pipelines.entry((format, samples)).or_insert_with(|| pipelines(&device, format, samples));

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

    let res = state.views.entry(entity).or_insert_with(|| {
        let uniform = uniform_buffer(&device, "snow view", &u);
        let surface = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("snow surface"),
            layout: &pipelines.surface.get_bind_group_layout(0),
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }],
        });
        ViewResources { uniform, sprites: None, surface, mask: None }
    });
    queue.write_buffer(&res.uniform, 0, bytes_of(&u));
    if res.sprites.as_ref().is_none_or(|(_, b)| *b != sim_gpu.particles) {
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("snow sprites"),
            layout: &pipelines.sprites.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: res.uniform.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: sim_gpu.particles.as_entire_binding() },
            ],
        });
        res.sprites = Some((group, sim_gpu.particles.clone()));
    }
    let size = camera.physical_target_size.unwrap_or(UVec2::ONE);
    if res.mask.as_ref().is_none_or(|m| m.size != size || m.samples != samples) {
        res.mask = Some(mask(&device, size, samples));
    }
    let mask = res.mask.as_ref().unwrap();

    let diagnostics = ctx.diagnostic_recorder();
    let diagnostics = diagnostics.as_deref();
    // Two passes, so each is timed on its own: the surface clears the mask, the sprites add to it.
    for (name, clear_mask) in [("avalanche_surface", true), ("avalanche_sprites", false)] {
        let mask_attachment = wgpu::RenderPassColorAttachment {
            view: &mask.view,
            depth_slice: None,
            resolve_target: mask.resolve.as_ref(),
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
                && let Some(mesher) = sim.mesher.as_ref()
            {
                pass.set_pipeline(&pipelines.surface);
                pass.set_bind_group(0, &res.surface, &[]);
                pass.set_vertex_buffer(0, mesher.vertices.slice(..));
                pass.draw_indirect(&mesher.state, GpuMesher::draw_args_offset());
            }
        } else if settings.sprites && sim.slots() > 0 {
            pass.set_pipeline(&pipelines.sprites);
            pass.set_bind_group(0, &res.sprites.as_ref().unwrap().0, &[]);
            pass.draw(0..6, 0..sim.slots());
        }
        span.end(&mut pass);
    }
}
