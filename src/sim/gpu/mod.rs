//! The GPU pipeline: hash → radix sort → cell ranges + reorder → forces + integration, per substep,
//! all in one compute pass. Independent of the ECS so that tests drive it directly; the render-world
//! systems in `sim/render_world.rs` call it each frame.

pub mod kernels;

use bytemuck::{bytes_of, cast_slice};
use wgpu::util::DeviceExt;

use super::grid::SimGrid;
use super::layout::{Particle, ScanUniform, SimUniform, SortUniform, StepCounters};
use crate::terrain::TerrainPlanes;
use kernels::Kernels;

/// Threads per workgroup in every kernel (`WORKGROUP_SIZE` in dispatch.wgsl).
pub const WORKGROUP_SIZE: u32 = 256;
/// Elements per block of the prefix scan (`BLOCK` in scan.wgsl).
pub const SCAN_BLOCK: u32 = 512;
/// Buckets per radix digit.
pub const RADIX: u32 = 16;

/// Why the GPU simulation cannot be built as configured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GpuSimError {
    #[error("the adapter has no compute shaders")]
    NoCompute,
    #[error("{what} needs {bytes} bytes in one buffer; the device allows {max}")]
    BufferTooLarge { what: &'static str, bytes: u64, max: u64 },
    #[error("invalid grid: {0}")]
    Grid(String),
}

/// Splits `groups` workgroups over x and y so neither exceeds `max_per_dim`.
pub fn dispatch_dims(groups: u32, max_per_dim: u32) -> (u32, u32) {
    if groups <= max_per_dim {
        (groups.max(1), 1)
    } else {
        (max_per_dim, groups.div_ceil(max_per_dim))
    }
}

/// Element counts of each prefix-scan level for `len` elements: level k+1 holds level k's block sums.
pub fn scan_levels(len: u32) -> Vec<u32> {
    let mut levels = vec![len.max(1)];
    while *levels.last().unwrap() > SCAN_BLOCK {
        levels.push(levels.last().unwrap().div_ceil(SCAN_BLOCK));
    }
    levels
}

/// Bytes of GPU memory per particle slot (particles, sorted copy, two key/value pairs, histogram).
pub const fn bytes_per_particle() -> u64 {
    let particle = std::mem::size_of::<Particle>() as u64;
    2 * particle + 4 * 4
}

fn storage(device: &wgpu::Device, label: &str, size: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16).next_multiple_of(16),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC | extra,
        mapped_at_creation: false,
    })
}

fn uniform_buffer<T: bytemuck::Pod>(device: &wgpu::Device, label: &str, value: &T) -> wgpu::Buffer {
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: bytes_of(value),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    })
}

fn bind(device: &wgpu::Device, pipeline: &wgpu::ComputePipeline, buffers: &[(u32, &wgpu::Buffer)]) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .map(|&(binding, buffer)| wgpu::BindGroupEntry { binding, resource: buffer.as_entire_binding() })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    })
}

/// GPU buffers, pipelines and bind groups of the simulation for a fixed capacity and grid.
///
/// Invariant: after each substep `particles` holds every slot in grid order, removed ones last.
pub struct GpuSim {
    pub grid: SimGrid,
    pub capacity: u32,
    max_groups: u32,
    kernels: Kernels,
    uniform: wgpu::Buffer,
    /// Canonical particle array (what rendering binds).
    pub particles: wgpu::Buffer,
    /// The reorder target, read by the step.
    pub sorted: wgpu::Buffer,
    pub keys: [wgpu::Buffer; 2],
    pub values: [wgpu::Buffer; 2],
    pub cell_start: wgpu::Buffer,
    pub cell_end: wgpu::Buffer,
    pub counters: wgpu::Buffer,
    /// Histogram and block sums: `scan_buffers[0]` is the sort histogram.
    _scan_buffers: Vec<wgpu::Buffer>,
    sort_uniforms: Vec<wgpu::Buffer>,
    scan_uniforms: Vec<wgpu::Buffer>,
    hash_group: wgpu::BindGroup,
    /// Per radix pass: (count, scatter).
    sort_groups: Vec<(wgpu::BindGroup, wgpu::BindGroup)>,
    /// Per scan level: (scan_blocks, add_block_sums).
    scan_groups: Vec<(wgpu::BindGroup, wgpu::BindGroup)>,
    cells_group: wgpu::BindGroup,
    step_group: Option<wgpu::BindGroup>,
    planes: Option<wgpu::Buffer>,
    /// Slots in use, as last written by [`GpuSim::set_num_particles`].
    num_particles: u32,
}

impl GpuSim {
    /// Checks that `capacity` particles and `grid` fit the device, then allocates everything.
    pub fn new(device: &wgpu::Device, grid: SimGrid, capacity: u32) -> Result<Self, GpuSimError> {
        Self::with_dispatch_limit(device, grid, capacity, u32::MAX)
    }

    /// As [`GpuSim::new`], folding dispatches past `max_groups` workgroups per dimension (also
    /// capped by the device limit); tests use a small value to exercise the 2-D fold.
    pub fn with_dispatch_limit(
        device: &wgpu::Device,
        grid: SimGrid,
        capacity: u32,
        max_groups: u32,
    ) -> Result<Self, GpuSimError> {
        grid.validate().map_err(GpuSimError::Grid)?;
        let limits = device.limits();
        if limits.max_compute_workgroups_per_dimension == 0 {
            return Err(GpuSimError::NoCompute);
        }
        let max_binding = (limits.max_storage_buffer_binding_size as u64).min(limits.max_buffer_size);
        let capacity = capacity.max(1);
        let particle_bytes = capacity as u64 * std::mem::size_of::<Particle>() as u64;
        for (what, bytes) in [
            ("the particle array", particle_bytes),
            ("the cell ranges", grid.num_cells() as u64 * 4),
        ] {
            if bytes > max_binding {
                return Err(GpuSimError::BufferTooLarge { what, bytes, max: max_binding });
            }
        }
        let max_groups = max_groups.min(limits.max_compute_workgroups_per_dimension).max(1);
        let kernels = Kernels::new(device);
        let uniform = uniform_buffer(device, "avalanche sim uniform", &SimUniform::default());
        let particles = storage(device, "avalanche particles", particle_bytes, wgpu::BufferUsages::VERTEX);
        let sorted = storage(device, "avalanche sorted particles", particle_bytes, wgpu::BufferUsages::empty());
        let pair = |name| storage(device, name, capacity as u64 * 4, wgpu::BufferUsages::empty());
        let keys = [pair("avalanche keys a"), pair("avalanche keys b")];
        let values = [pair("avalanche values a"), pair("avalanche values b")];
        let cell_bytes = grid.num_cells() as u64 * 4;
        let cell_start = storage(device, "avalanche cell start", cell_bytes, wgpu::BufferUsages::empty());
        let cell_end = storage(device, "avalanche cell end", cell_bytes, wgpu::BufferUsages::empty());
        let counters = storage(device, "avalanche counters", 16, wgpu::BufferUsages::empty());

        let levels = scan_levels(RADIX * capacity.div_ceil(WORKGROUP_SIZE));
        let mut scan_buffers: Vec<wgpu::Buffer> =
            levels.iter().map(|&len| storage(device, "avalanche scan level", len as u64 * 4, wgpu::BufferUsages::empty())).collect();
        scan_buffers.push(storage(device, "avalanche scan total", 4, wgpu::BufferUsages::empty()));
        let scan_uniforms: Vec<wgpu::Buffer> =
            levels.iter().map(|_| uniform_buffer(device, "avalanche scan uniform", &ScanUniform::default())).collect();
        let scan_groups = (0..levels.len())
            .map(|k| {
                let entries = [(0, &scan_uniforms[k]), (1, &scan_buffers[k]), (2, &scan_buffers[k + 1])];
                (bind(device, &kernels.scan_blocks, &entries), bind(device, &kernels.add_block_sums, &entries))
            })
            .collect();

        let passes = grid.radix_passes();
        let sort_uniforms: Vec<wgpu::Buffer> =
            (0..passes).map(|_| uniform_buffer(device, "avalanche sort uniform", &SortUniform::default())).collect();
        let hist = &scan_buffers[0];
        let sort_groups = (0..passes as usize)
            .map(|p| {
                let (i, o) = (p % 2, 1 - p % 2);
                let count = bind(device, &kernels.count, &[(0, &sort_uniforms[p]), (1, &keys[i]), (5, hist)]);
                let scatter = bind(
                    device,
                    &kernels.scatter,
                    &[(0, &sort_uniforms[p]), (1, &keys[i]), (2, &values[i]), (3, &keys[o]), (4, &values[o]), (5, hist)],
                );
                (count, scatter)
            })
            .collect();
        let hash_group = bind(device, &kernels.hash, &[(0, &uniform), (1, &particles), (2, &keys[0]), (3, &values[0])]);
        let f = passes as usize % 2;
        let cells_group = bind(
            device,
            &kernels.find_cells,
            &[(0, &uniform), (1, &keys[f]), (2, &values[f]), (3, &particles), (4, &sorted), (5, &cell_start), (6, &cell_end)],
        );
        Ok(Self {
            grid,
            capacity,
            max_groups,
            kernels,
            uniform,
            particles,
            sorted,
            keys,
            values,
            cell_start,
            cell_end,
            counters,
            _scan_buffers: scan_buffers,
            sort_uniforms,
            scan_uniforms,
            hash_group,
            sort_groups,
            scan_groups,
            cells_group,
            step_group: None,
            planes: None,
            num_particles: 0,
        })
    }

    /// Uploads the terrain's collision planes; `Err` (and the previous terrain kept) if too large.
    pub fn upload_terrain(&mut self, device: &wgpu::Device, planes: &TerrainPlanes) -> Result<(), GpuSimError> {
        let bytes = (planes.planes.len() * 16) as u64;
        let limits = device.limits();
        let max = (limits.max_storage_buffer_binding_size as u64).min(limits.max_buffer_size);
        if bytes > max {
            return Err(GpuSimError::BufferTooLarge { what: "the terrain planes", bytes, max });
        }
        let buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("avalanche terrain planes"),
            contents: cast_slice(planes.planes.as_slice()),
            usage: wgpu::BufferUsages::STORAGE,
        });
        self.step_group = Some(bind(
            device,
            &self.kernels.step,
            &[
                (0, &self.uniform),
                (1, &self.sorted),
                (2, &self.cell_start),
                (3, &self.cell_end),
                (4, &buffer),
                (5, &self.particles),
                (6, &self.counters),
                (7, &self.keys[self.sorted_pair()]),
            ],
        ));
        self.planes = Some(buffer);
        Ok(())
    }

    pub fn has_terrain(&self) -> bool {
        self.step_group.is_some()
    }

    pub fn num_particles(&self) -> u32 {
        self.num_particles
    }

    /// Writes particles into slots `first..first + len` (caller keeps within capacity).
    pub fn write_particles(&self, queue: &wgpu::Queue, first: u32, particles: &[Particle]) {
        debug_assert!(first as usize + particles.len() <= self.capacity as usize);
        if !particles.is_empty() {
            queue.write_buffer(&self.particles, first as u64 * 32, cast_slice(particles));
        }
    }

    /// Zeroes the removal counters.
    pub fn reset_counters(&self, queue: &wgpu::Queue) {
        queue.write_buffer(&self.counters, 0, bytes_of(&StepCounters::default()));
    }

    /// Writes this frame's uniform, with `n` slots in use, and the sort/scan sizes for `n`.
    pub fn write_uniform(&mut self, queue: &wgpu::Queue, uniform: &SimUniform, n: u32) {
        let n = n.min(self.capacity);
        let mut u = *uniform;
        u.num_particles = n;
        u.grid_dims = self.grid.dims.to_array();
        u.num_cells = self.grid.num_cells();
        u.cell_size = self.grid.cell_size;
        queue.write_buffer(&self.uniform, 0, bytes_of(&u));
        if n != self.num_particles {
            let tiles = n.div_ceil(WORKGROUP_SIZE);
            for (p, buffer) in self.sort_uniforms.iter().enumerate() {
                let s = SortUniform { num_keys: n, num_tiles: tiles, shift: p as u32 * super::grid::RADIX_BITS, _pad: 0 };
                queue.write_buffer(buffer, 0, bytes_of(&s));
            }
            for (len, buffer) in scan_levels(RADIX * tiles).iter().zip(&self.scan_uniforms) {
                queue.write_buffer(buffer, 0, bytes_of(&ScanUniform { len: *len, ..Default::default() }));
            }
            self.num_particles = n;
        }
    }

    fn dispatch(&self, pass: &mut wgpu::ComputePass, pipeline: &wgpu::ComputePipeline, group: &wgpu::BindGroup, groups: u32) {
        let (x, y) = dispatch_dims(groups, self.max_groups);
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, group, &[]);
        pass.dispatch_workgroups(x, y, 1);
    }

    fn encode_scan(&self, pass: &mut wgpu::ComputePass, len: u32) {
        let levels = scan_levels(len);
        for (k, &l) in levels.iter().enumerate() {
            self.dispatch(pass, &self.kernels.scan_blocks, &self.scan_groups[k].0, l.div_ceil(SCAN_BLOCK));
        }
        for k in (0..levels.len() - 1).rev() {
            self.dispatch(pass, &self.kernels.add_block_sums, &self.scan_groups[k].1, levels[k].div_ceil(WORKGROUP_SIZE));
        }
    }

    /// Hash, sort, cell ranges and reorder (everything before the force pass).
    pub fn encode_grid(&self, pass: &mut wgpu::ComputePass) {
        let n = self.num_particles;
        if n == 0 {
            return;
        }
        let groups = n.div_ceil(WORKGROUP_SIZE);
        self.dispatch(pass, &self.kernels.hash, &self.hash_group, groups);
        for (count, scatter) in &self.sort_groups {
            self.dispatch(pass, &self.kernels.count, count, groups);
            self.encode_scan(pass, RADIX * groups);
            self.dispatch(pass, &self.kernels.scatter, scatter, groups);
        }
        self.dispatch(pass, &self.kernels.find_cells, &self.cells_group, groups);
    }

    /// Encodes `substeps` full substeps. Does nothing before a terrain is uploaded.
    pub fn encode_substeps(&self, encoder: &mut wgpu::CommandEncoder, substeps: u32) {
        let Some(step_group) = &self.step_group else { return };
        if self.num_particles == 0 || substeps == 0 {
            return;
        }
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("avalanche substeps"),
            timestamp_writes: None,
        });
        for _ in 0..substeps {
            self.encode_grid(&mut pass);
            self.dispatch(&mut pass, &self.kernels.step, step_group, self.num_particles.div_ceil(WORKGROUP_SIZE));
        }
    }

    /// Index of the buffer pair holding the sorted keys and values.
    pub fn sorted_pair(&self) -> usize {
        self.grid.radix_passes() as usize % 2
    }
}

/// Copies `bytes` of `buffer` to the CPU, waiting for the GPU (tests, benchmarks, `--headless`).
pub fn read_buffer_blocking(device: &wgpu::Device, queue: &wgpu::Queue, buffer: &wgpu::Buffer, bytes: u64) -> Vec<u8> {
    let size = bytes.next_multiple_of(4).max(4);
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("avalanche blocking readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
    queue.submit([encoder.finish()]);
    staging.map_async(wgpu::MapMode::Read, .., |r| r.expect("map readback buffer"));
    device.poll(wgpu::PollType::wait_indefinitely()).expect("GPU poll");
    let mut data = staging.get_mapped_range(..).to_vec();
    staging.unmap();
    data.truncate(bytes as usize);
    data
}

/// A device of its own, outside any Bevy app, for tests, benchmarks and tools. Honours
/// `WGPU_BACKEND`, `WGPU_ADAPTER_NAME` and `WGPU_FORCE_FALLBACK_ADAPTER` like Bevy does.
pub fn headless_device() -> Result<(wgpu::Device, wgpu::Queue, wgpu::AdapterInfo), String> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let force_fallback_adapter = std::env::var("WGPU_FORCE_FALLBACK_ADAPTER").is_ok_and(|v| !(v.is_empty() || v == "0" || v == "false"));
    let adapter = bevy::tasks::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter,
        compatible_surface: None,
    }))
    .map_err(|e| format!("no GPU adapter (install a Vulkan driver such as Mesa's lavapipe): {e}"))?;
    let info = adapter.get_info();
    let (device, queue) = bevy::tasks::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("avalanche headless device"),
        required_limits: adapter.limits(),
        ..Default::default()
    }))
    .map_err(|e| format!("could not open {}: {e}", info.name))?;
    Ok((device, queue, info))
}
