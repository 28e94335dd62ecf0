//! The glitter post-process: a camera component and a fullscreen pass in `EarlyPostProcess`
//! (after the main pass, before tonemapping) reading the snow mask the snow draws wrote.

use std::collections::HashMap;

use bevy::math::{Mat4, Vec2, Vec3};
use bevy::prelude::*;
use bevy::render::camera::ExtractedCamera;
use bevy::render::diagnostic::RecordDiagnostics;
use bevy::render::extract_component::ExtractComponent;
use bevy::render::renderer::{RenderContext, RenderDevice, RenderQueue, ViewQuery};
use bevy::render::view::{ExtractedView, ViewTarget};
use bytemuck::{Pod, Zeroable, bytes_of};

use super::SnowLighting;
use super::draw::SnowViewResources;
use crate::compute::{PipelinesCreated, counting_pipelines, uniform_buffer};

/// The glitter post-process shader.
pub const GLITTER_WGSL: &str = include_str!("glitter.wgsl");

/// Sparkles on the snow for a camera with [`super::SnowRendering`].
#[derive(Component, ExtractComponent, Reflect, Clone, Copy, Debug)]
#[reflect(Component)]
pub struct SnowGlitter {
    /// Brightness of a full sparkle relative to the direct light.
    pub intensity: f32,
    /// Fraction of sparkle cells that hold a facet (0..=1).
    pub density: f32,
    /// Edge of a sparkle cell on the snow (m).
    pub size: f32,
    /// Phong exponent of a facet: higher is smaller, sharper glints.
    pub sharpness: f32,
    /// Spread of facet tilts around the surface normal.
    pub roughness: f32,
}

impl Default for SnowGlitter {
    fn default() -> Self {
        Self { intensity: 0.6, density: 0.08, size: 0.06, sharpness: 400.0, roughness: 0.6 }
    }
}

/// Twin of `Glitter` in glitter.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GlitterUniform {
    /// Inverse view-projection: clip space to world.
    pub world_from_clip: Mat4,
    /// Camera position (m).
    pub camera_position: Vec3,
    /// [`SnowGlitter::intensity`].
    pub intensity: f32,
    /// Unit vector towards the light.
    pub light_direction: Vec3,
    /// [`SnowGlitter::density`], clamped to 0..=1.
    pub density: f32,
    /// Light colour × illuminance × the camera's exposure.
    pub light_color: Vec3,
    /// [`SnowGlitter::sharpness`], at least 1.
    pub sharpness: f32,
    /// Target size (px).
    pub viewport: Vec2,
    /// [`SnowGlitter::roughness`].
    pub roughness: f32,
    /// Padding to the WGSL layout.
    pub _pad: f32,
}
/// A view's glitter uniform (render world, on the view entity), written each frame in
/// `RenderSystems::PrepareResources`.
#[derive(Component)]
pub struct GlitterViewResources {
    format: wgpu::TextureFormat,
    uniform: wgpu::Buffer,
}

/// The glitter pipelines per target format, made when a view first needs them.
#[derive(Resource, Default)]
pub struct GlitterPipelines(HashMap<wgpu::TextureFormat, wgpu::RenderPipeline>);

fn pipeline(device: &wgpu::Device, format: wgpu::TextureFormat) -> wgpu::RenderPipeline {
    let module =
        device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some("snow glitter"), source: wgpu::ShaderSource::Wgsl(GLITTER_WGSL.into()) });
    crate::compute::note_pipeline();
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("snow glitter"),
        layout: None,
        vertex: wgpu::VertexState { module: &module, entry_point: Some("vertex"), compilation_options: Default::default(), buffers: &[] },
        primitive: Default::default(),
        depth_stencil: None,
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fragment"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// Makes the pipeline for each glittering view's format and writes its uniform.
#[allow(clippy::type_complexity)]
pub fn prepare_glitter_views(
    mut commands: Commands,
    mut views: Query<(Entity, &ExtractedView, &ExtractedCamera, &ViewTarget, &SnowGlitter, Option<&mut GlitterViewResources>)>,
    lighting: Res<SnowLighting>,
    mut pipelines: ResMut<GlitterPipelines>,
    mut created: ResMut<PipelinesCreated>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    let device = device.wgpu_device();
    for (entity, extracted, camera, target, settings, resources) in &mut views {
        let format = target.main_texture_format();
        pipelines.0.entry(format).or_insert_with(|| {
            let (made, n) = counting_pipelines(|| pipeline(device, format));
            created.0 += n;
            made
        });
        let view_from_world = extracted.world_from_view.to_matrix().inverse();
        let size = camera.physical_target_size.unwrap_or(UVec2::ONE).as_vec2();
        let u = GlitterUniform {
            world_from_clip: (extracted.clip_from_view * view_from_world).inverse(),
            camera_position: extracted.world_from_view.translation(),
            intensity: settings.intensity,
            light_direction: lighting.direction,
            density: settings.density.clamp(0.0, 1.0),
            light_color: lighting.color * camera.exposure,
            sharpness: settings.sharpness.max(1.0),
            viewport: size,
            roughness: settings.roughness,
            _pad: 0.0,
        };
        match resources {
            Some(mut res) => {
                queue.write_buffer(&res.uniform, 0, bytes_of(&u));
                res.format = format;
            }
            None => {
                commands.entity(entity).insert(GlitterViewResources { format, uniform: uniform_buffer(device, "snow glitter", &u) });
            }
        }
    }
}

/// The glitter post-process of one view. Its bind group is made here, each frame, as Bevy's own
/// post-processing does: the view's source texture alternates between frames.
pub fn glitter_pass(
    view: ViewQuery<(&ViewTarget, &GlitterViewResources, &SnowViewResources), With<SnowGlitter>>,
    pipelines: Res<GlitterPipelines>,
    mut ctx: RenderContext,
) {
    // `With<SnowGlitter>`: a view whose glitter was removed keeps its (small) resources, unused.
    let (target, res, snow) = view.into_inner();
    let Some(pipeline) = pipelines.0.get(&res.format) else { return };
    let device = ctx.render_device().wgpu_device().clone();
    let post = target.post_process_write();
    let source: &wgpu::TextureView = post.source;
    let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("snow glitter"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry { binding: 0, resource: res.uniform.as_entire_binding() },
            wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(source) },
            wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::TextureView(snow.mask.resolved()) },
        ],
    });
    let diagnostics = ctx.diagnostic_recorder();
    let diagnostics = diagnostics.as_deref();
    let mut pass = ctx.command_encoder().begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("snow glitter"),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: post.destination,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations::default(),
        })],
        depth_stencil_attachment: None,
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    });
    let span = diagnostics.pass_span(&mut pass, "avalanche_glitter");
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, &group, &[]);
    pass.draw(0..3, 0..1);
    span.end(&mut pass);
}
