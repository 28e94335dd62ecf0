//! Compute building blocks shared by the simulation and the mesher: buffer and bind-group helpers,
//! dispatches folded past the 65,535-workgroup limit, a multi-level prefix scan, blocking reads
//! for tests and tools, and a device of its own outside Bevy.
//!
//! Internal, hidden from the documentation: the building blocks this crate's tests, benchmark and
//! scenario runner drive directly; not a stable API.

pub mod constants;
pub mod readback;
pub mod scan;

use std::borrow::Cow;
use std::cell::Cell;

use bevy::prelude::Resource;

use bytemuck::bytes_of;
use wgpu::util::DeviceExt;

pub use constants::WORKGROUP_SIZE;

/// `dispatch.wgsl`: linear indices of dispatches folded into two dimensions.
pub const DISPATCH_WGSL: &str = include_str!("dispatch.wgsl");

/// Splits `groups` workgroups over x and y so neither exceeds `max_per_dim`.
pub fn dispatch_dims(groups: u32, max_per_dim: u32) -> (u32, u32) {
    if groups <= max_per_dim { (groups.max(1), 1) } else { (max_per_dim, groups.div_ceil(max_per_dim)) }
}

/// Records one dispatch of `groups` workgroups (at least one), folded past `max_per_dim`.
pub fn dispatch(pass: &mut wgpu::ComputePass, pipeline: &wgpu::ComputePipeline, group: &wgpu::BindGroup, groups: u32, max_per_dim: u32) {
    let (x, y) = dispatch_dims(groups, max_per_dim);
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, group, &[]);
    pass.dispatch_workgroups(x, y, 1);
}

thread_local! {
    /// Pipelines this thread has created (see [`counting_pipelines`]).
    static PIPELINES: Cell<u64> = const { Cell::new(0) };
}

/// Notes that a pipeline was created on this thread; every pipeline this crate makes passes here.
pub fn note_pipeline() {
    PIPELINES.with(|n| n.set(n.get() + 1));
}

/// Runs `f` and returns its result with the number of pipelines it created.
pub fn counting_pipelines<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let before = PIPELINES.with(Cell::get);
    let out = f();
    (out, PIPELINES.with(Cell::get) - before)
}

/// Render world: the pipelines this crate's render-world systems have created so far. A frame
/// with no change of configuration, target format or sample count creates none. A counter
/// rather than a value, so the systems that compile need no order among themselves.
#[derive(Resource, Debug, Default)]
pub struct PipelinesCreated(std::sync::atomic::AtomicU64);

impl PipelinesCreated {
    /// Counts `n` more pipelines.
    pub fn add(&self, n: u64) {
        self.0.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    }

    /// The pipelines counted so far.
    pub fn get(&self) -> u64 {
        self.0.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// One WGSL source: the shared constants ([`constants::SHARED_WGSL`]), then `parts`, joined;
/// their `#define_import_path` and `#import` lines (with which Bevy's shader system composes the
/// same files as libraries) are dropped, as plain WGSL has no such directives: each part's
/// imports must come before it in `parts`.
pub fn wgsl_source(parts: &[&str]) -> String {
    let lines = std::iter::once(constants::SHARED_WGSL).chain(parts.iter().copied()).flat_map(str::lines);
    let directive = |l: &str| l.trim_start().starts_with("#define_import_path") || l.trim_start().starts_with("#import");
    lines.filter(|l| !directive(l)).collect::<Vec<_>>().join("\n")
}

/// Why the device refused a kernel: its WGSL, a limit the kernel exceeds (workgroup storage,
/// bindings), or a lost device.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("compiling {label}: {message}")]
pub struct KernelError {
    /// The module.
    pub label: String,
    /// What the device said.
    pub message: String,
}

/// Runs `f` inside error scopes on `device` and returns what they caught (out-of-memory,
/// internal and validation errors; the first found).
///
/// wgpu 29 as Bevy 0.19 builds it (without its `std` feature) keeps one error-scope stack per
/// device rather than per thread, so scopes pushed from two threads at once pop out of order
/// (a panic). Every scope this crate opens goes through here, one at a time.
pub fn scoped<T>(device: &wgpu::Device, f: impl FnOnce() -> T) -> (T, Option<wgpu::Error>) {
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let scopes = [wgpu::ErrorFilter::OutOfMemory, wgpu::ErrorFilter::Internal, wgpu::ErrorFilter::Validation].map(|filter| device.push_error_scope(filter));
    let out = f();
    // Innermost first.
    let mut error = None;
    for scope in scopes.into_iter().rev() {
        if let Some(e) = bevy::tasks::block_on(scope.pop()) {
            error.get_or_insert(e);
        }
    }
    (out, error)
}

/// Compiles one WGSL module (its `parts` joined) and a pipeline per entry point, layouts derived
/// from the shader; what the device refuses is returned rather than raised.
pub fn compile(
    device: &wgpu::Device,
    label: &str,
    parts: &[&str],
    entries: &[&str],
    options: wgpu::PipelineCompilationOptions,
) -> Result<Vec<wgpu::ComputePipeline>, KernelError> {
    let (pipelines, error) = scoped(device, || {
        let source = wgpu::ShaderSource::Wgsl(Cow::Owned(wgsl_source(parts)));
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(label), source });
        entries
            .iter()
            .map(|entry| {
                note_pipeline();
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(entry),
                    layout: None,
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: options.clone(),
                    cache: None,
                })
            })
            .collect()
    });
    match error {
        None => Ok(pipelines),
        Some(e) => Err(KernelError { label: label.to_owned(), message: e.to_string() }),
    }
}

/// A storage buffer of at least `size` bytes (rounded up to 16), copyable both ways.
pub fn storage(device: &wgpu::Device, label: &str, size: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16).next_multiple_of(16),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC | extra,
        mapped_at_creation: false,
    })
}

/// A uniform buffer holding `value`.
pub fn uniform_buffer<T: bytemuck::Pod>(device: &wgpu::Device, label: &str, value: &T) -> wgpu::Buffer {
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: bytes_of(value),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    })
}

/// A bind group for group 0 of `pipeline`, each buffer bound whole at its binding.
pub fn bind(device: &wgpu::Device, pipeline: &wgpu::ComputePipeline, buffers: &[(u32, &wgpu::Buffer)]) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> =
        buffers.iter().map(|&(binding, buffer)| wgpu::BindGroupEntry { binding, resource: buffer.as_entire_binding() }).collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &pipeline.get_bind_group_layout(0), entries: &entries })
}

/// The smaller of the device's largest storage binding and largest buffer (bytes).
pub fn max_binding(device: &wgpu::Device) -> u64 {
    let limits = device.limits();
    limits.max_storage_buffer_binding_size.min(limits.max_buffer_size)
}

/// Why a buffer could not be copied back: the device was lost, or the mapping failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("reading a GPU buffer back: {0}")]
pub struct GpuReadError(pub String);

/// Copies `bytes` of `buffer` to the CPU, waiting for the GPU (tests, benchmarks, `--headless`).
pub fn read_buffer_blocking(device: &wgpu::Device, queue: &wgpu::Queue, buffer: &wgpu::Buffer, bytes: u64) -> Result<Vec<u8>, GpuReadError> {
    let size = bytes.next_multiple_of(4).max(4);
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("avalanche blocking readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    // A lost device makes the copy and the mapping invalid: an error, not a panic.
    let (sender, mapped) = std::sync::mpsc::channel();
    let ((), error) = scoped(device, || {
        let mut encoder = device.create_command_encoder(&Default::default());
        encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
        queue.submit([encoder.finish()]);
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = sender.send(r);
        });
    });
    if let Some(e) = error {
        return Err(GpuReadError(e.to_string()));
    }
    device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuReadError(e.to_string()))?;
    // The callback may run in another thread's poll of the same device, a moment after ours
    // returns: wait for it (a lost device calls it with an error).
    match mapped.recv_timeout(std::time::Duration::from_secs(60)) {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(GpuReadError(e.to_string())),
        Err(_) => return Err(GpuReadError("the buffer was not mapped within 60 s".into())),
    }
    let mut data = readback::read_mapped(&staging, size, <[u8]>::to_vec).ok_or_else(|| GpuReadError("the device released the buffer (lost)".into()))?;
    staging.unmap();
    data.truncate(bytes as usize);
    Ok(data)
}

/// A device of its own, outside any Bevy app, for tests, benchmarks and tools. Honours
/// `WGPU_BACKEND`, `WGPU_ADAPTER_NAME` and `WGPU_FORCE_FALLBACK_ADAPTER` like Bevy does.
pub fn headless_device() -> Result<(wgpu::Device, wgpu::Queue, wgpu::AdapterInfo), String> {
    headless_device_with(|_| {})
}

/// As [`headless_device`], the adapter's limits changed by `limit` (lowered, to see how the
/// crate meets a smaller device); no optional feature is asked for.
pub fn headless_device_with(limit: impl FnOnce(&mut wgpu::Limits)) -> Result<(wgpu::Device, wgpu::Queue, wgpu::AdapterInfo), String> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let force_fallback_adapter = std::env::var("WGPU_FORCE_FALLBACK_ADAPTER").is_ok_and(|v| !(v.is_empty() || v == "0" || v == "false"));
    let adapter = bevy::tasks::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter,
        compatible_surface: None,
    }))
    .map_err(|e| format!("no GPU adapter (install a Vulkan driver such as Mesa's lavapipe): {e}"))?;
    let info = adapter.get_info();
    let mut required_limits = adapter.limits();
    limit(&mut required_limits);
    let (device, queue) = bevy::tasks::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("avalanche headless device"),
        required_limits,
        ..Default::default()
    }))
    .map_err(|e| format!("could not open {}: {e}", info.name))?;
    Ok((device, queue, info))
}
