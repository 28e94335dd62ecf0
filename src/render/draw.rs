//! The snow draw: pipelines from Bevy's `PipelineCache`, specialised per (target format, sample
//! count) in `Queue`, and per view a uniform, the snow mask (from Bevy's `TextureCache`) and bind
//! groups, made in `Prepare` as components on the view entity; one render pass per view after the
//! opaque phase.

use std::num::NonZeroU64;

use bevy::asset::load_embedded_asset;
use bevy::core_pipeline::core_3d::CORE_3D_DEPTH_FORMAT;
use bevy::mesh::VertexBufferLayout;
use bevy::pbr::DistanceFog;
use bevy::prelude::*;
use bevy::render::camera::ExtractedCamera;
use bevy::render::diagnostic::RecordDiagnostics;
use bevy::render::render_resource::binding_types::{storage_buffer_read_only_sized, uniform_buffer_sized};
use bevy::render::render_resource::{
    BindGroup, BindGroupLayoutDescriptor, BindGroupLayoutEntries, CachedRenderPipelineId, FragmentState, PipelineCache, RenderPipelineDescriptor, ShaderStages,
    SpecializedRenderPipeline, SpecializedRenderPipelines, StoreOp, TextureView, VertexState,
};
use bevy::render::renderer::{RenderContext, RenderDevice, RenderQueue, ViewQuery};
use bevy::render::texture::TextureCache;
use bevy::render::view::{ExtractedView, ViewDepthTexture, ViewTarget};
use bevy::shader::Shader;
use bytemuck::bytes_of;

use super::view::SnowView;
use super::{SnowLighting, SnowRendering};
use crate::compute::{PipelinesCreated, counting_pipelines, uniform_buffer};
use crate::mesher::GpuSurfaceState;
use crate::mesher::gpu::{GpuMesher, VERTEX_BYTES};
use crate::sim::GpuSimState;

/// The draws' shared part (the view uniform, lighting and fog) with the particle layout it reads,
/// for validating the draws as plain WGSL; Bevy composes the same files as shader libraries.
pub const SNOW_WGSL: &str = concat!(include_str!("../sim/particle.wgsl"), "\n", include_str!("snow.wgsl"));
pub const SPRITES_WGSL: &str = include_str!("sprites.wgsl");
pub const SURFACE_WGSL: &str = include_str!("surface.wgsl");

/// Format of the snow mask the draws write beside colour: world normal × ½ + ½, alpha 1 on snow.
pub const SNOW_MASK_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;

/// The snow draws' pipeline source (render world, made at `RenderStartup`): the bind group
/// layouts and the embedded shaders, specialised per [`SnowPipelineKey`] through the
/// `PipelineCache`.
#[derive(Resource)]
pub struct SnowPipelines {
    /// Group 0 of the surface: the view uniform.
    surface_layout: BindGroupLayoutDescriptor,
    /// Group 0 of the sprites: the view uniform and the particle buffer.
    sprites_layout: BindGroupLayoutDescriptor,
    sprites_shader: Handle<Shader>,
    surface_shader: Handle<Shader>,
}

impl FromWorld for SnowPipelines {
    fn from_world(world: &mut World) -> Self {
        let view = uniform_buffer_sized(false, NonZeroU64::new(size_of::<SnowView>() as u64));
        Self {
            surface_layout: BindGroupLayoutDescriptor::new("snow surface", &BindGroupLayoutEntries::single(ShaderStages::VERTEX_FRAGMENT, view)),
            sprites_layout: BindGroupLayoutDescriptor::new(
                "snow sprites",
                &BindGroupLayoutEntries::sequential(
                    ShaderStages::VERTEX_FRAGMENT,
                    (view, storage_buffer_read_only_sized(false, None), storage_buffer_read_only_sized(false, None)),
                ),
            ),
            sprites_shader: load_embedded_asset!(world, "sprites.wgsl"),
            surface_shader: load_embedded_asset!(world, "surface.wgsl"),
        }
    }
}

/// One of the snow draws.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub enum SnowDraw {
    /// The particles as sphere impostors.
    Sprites,
    /// The marching-cubes surface.
    Surface,
}

/// What a snow draw pipeline is specialised for.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub struct SnowPipelineKey {
    /// Which draw.
    pub draw: SnowDraw,
    /// The view's main texture format.
    pub format: wgpu::TextureFormat,
    /// The view's MSAA sample count.
    pub samples: u32,
}

impl SpecializedRenderPipeline for SnowPipelines {
    type Key = SnowPipelineKey;

    fn specialize(&self, key: SnowPipelineKey) -> RenderPipelineDescriptor {
        // Called once per new key (`SpecializedRenderPipelines` caches the rest).
        crate::compute::note_pipeline();
        let (label, layout, shader, buffers, cull_mode) = match key.draw {
            SnowDraw::Sprites => ("snow sprites", &self.sprites_layout, &self.sprites_shader, vec![], None),
            SnowDraw::Surface => {
                let vertex = VertexBufferLayout::from_vertex_formats(wgpu::VertexStepMode::Vertex, [wgpu::VertexFormat::Float32x4; 2]);
                debug_assert_eq!(vertex.array_stride, VERTEX_BYTES);
                ("snow surface", &self.surface_layout, &self.surface_shader, vec![vertex], Some(wgpu::Face::Back))
            }
        };
        let target = |format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL });
        RenderPipelineDescriptor {
            label: Some(label.into()),
            layout: vec![layout.clone()],
            vertex: VertexState { shader: shader.clone(), entry_point: Some("vertex".into()), buffers, ..default() },
            primitive: wgpu::PrimitiveState { cull_mode, ..default() },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: CORE_3D_DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::GreaterEqual),
                stencil: default(),
                bias: default(),
            }),
            multisample: wgpu::MultisampleState { count: key.samples, ..default() },
            fragment: Some(FragmentState {
                shader: shader.clone(),
                entry_point: Some("fragment".into()),
                targets: vec![target(key.format), target(SNOW_MASK_FORMAT)],
                ..default()
            }),
            ..default()
        }
    }
}

/// A view's snow draw pipelines (render world, on the view entity), specialised in
/// `RenderSystems::Queue`.
#[derive(Component)]
pub struct SnowViewPipelines {
    sprites: CachedRenderPipelineId,
    surface: CachedRenderPipelineId,
}

/// Specialises the snow draws for each snow view's format and sample count (a new pair is
/// compiled once and counted in [`PipelinesCreated`]).
pub fn queue_snow_pipelines(
    mut commands: Commands,
    views: Query<(Entity, &ExtractedView, &Msaa), With<SnowRendering>>,
    source: Res<SnowPipelines>,
    cache: Res<PipelineCache>,
    mut specialized: ResMut<SpecializedRenderPipelines<SnowPipelines>>,
    created: Res<PipelinesCreated>,
) {
    for (entity, extracted, msaa) in &views {
        let mut id = |draw| {
            let key = SnowPipelineKey { draw, format: extracted.target_format, samples: msaa.samples() };
            let (id, n) = counting_pipelines(|| specialized.specialize(&cache, &source, key));
            created.add(n);
            id
        };
        let pipelines = SnowViewPipelines { sprites: id(SnowDraw::Sprites), surface: id(SnowDraw::Surface) };
        commands.entity(entity).insert(pipelines);
    }
}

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
    uniform: wgpu::Buffer,
    surface: BindGroup,
    /// Sprite bind group and the particle and tag buffers it was made for.
    sprites: Option<(BindGroup, [wgpu::Buffer; 2])>,
    /// This frame's snow mask.
    pub mask: SnowMask,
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
/// frame; the sprites' again when the particle buffer changes).
#[allow(clippy::too_many_arguments)]
pub fn prepare_snow_views(
    mut commands: Commands,
    mut views: Query<PreparedView>,
    sim: Res<GpuSimState>,
    (lighting, second): (Res<SnowLighting>, Res<super::SimSecond>),
    source: Res<SnowPipelines>,
    cache: Res<PipelineCache>,
    mut textures: ResMut<TextureCache>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    for (entity, extracted, camera, msaa, settings, fog, glitter, resources) in &mut views {
        let mut u = view_uniform(extracted, camera, settings, fog, glitter, &lighting);
        u.sim_second = second.0 as u32;
        let size = camera.physical_target_size.unwrap_or(UVec2::ONE);
        let mask = mask(&device, &mut textures, size, msaa.samples());
        // The tags swap buffers with the particles' reorder; the group follows both.
        let buffers = sim.sim.as_ref().map(|s| [s.particles.clone(), s.tags_buffer().clone()]);
        let sprites = |uniform: &wgpu::Buffer| {
            buffers.clone().map(|[particles, tags]| {
                let entries = [
                    wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() },
                    wgpu::BindGroupEntry { binding: 1, resource: particles.as_entire_binding() },
                    wgpu::BindGroupEntry { binding: 2, resource: tags.as_entire_binding() },
                ];
                let group = device.create_bind_group("snow sprites", &cache.get_bind_group_layout(&source.sprites_layout), &entries);
                (group, [particles, tags])
            })
        };
        match resources {
            Some(mut res) => {
                queue.write_buffer(&res.uniform, 0, bytes_of(&u));
                if res.sprites.as_ref().map(|(_, b)| b) != buffers.as_ref() {
                    res.sprites = sprites(&res.uniform);
                }
                res.mask = mask;
            }
            None => {
                let uniform = uniform_buffer(device.wgpu_device(), "snow view", &u);
                let entries = [wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }];
                let surface = device.create_bind_group("snow surface", &cache.get_bind_group_layout(&source.surface_layout), &entries);
                let sprites = sprites(&uniform);
                commands.entity(entity).insert(SnowViewResources { uniform, surface, sprites, mask });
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
    (u.sprite_colors, u.sprite_color_scale) = settings.sprite_colors.shader_mode();
    u
}

/// What `draw_snow` reads of a view.
type DrawnView<'a> = (&'a ViewTarget, &'a ViewDepthTexture, &'a SnowRendering, &'a SnowViewResources, &'a SnowViewPipelines);

pub fn draw_snow(view: ViewQuery<DrawnView>, sim: Res<GpuSimState>, surface: Option<Res<GpuSurfaceState>>, cache: Res<PipelineCache>, mut ctx: RenderContext) {
    let (target, depth, settings, res, pipelines) = view.into_inner();
    // Both compiled, or neither drawn (the cache compiles asynchronously unless told otherwise).
    let (Some(sprites), Some(surface_pipeline)) = (cache.get_render_pipeline(pipelines.sprites), cache.get_render_pipeline(pipelines.surface)) else {
        return;
    };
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
                pass.set_pipeline(surface_pipeline);
                pass.set_bind_group(0, &*res.surface, &[]);
                pass.set_vertex_buffer(0, mesher.vertices.slice(..));
                pass.draw_indirect(&mesher.state, GpuMesher::draw_args_offset());
            }
        } else if settings.sprites
            && sim.slots() > 0
            && let Some((group, _)) = &res.sprites
        {
            pass.set_pipeline(sprites);
            pass.set_bind_group(0, &**group, &[]);
            pass.draw(0..6, 0..sim.slots());
        }
        span.end(&mut pass);
    }
}
