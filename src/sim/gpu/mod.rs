//! The GPU pipeline: hash and count by cell → scan → scatter → stable order + reorder → forces +
//! integration, per substep, all in one compute pass. Independent of the ECS so that tests drive
//! it directly; the render-world systems in `sim/render_world.rs` call it each frame.
//!
//! Internal, hidden from the documentation: the building blocks this crate's tests, benchmark and
//! scenario runner drive directly; not a stable API.

pub mod cells;
pub mod history;
pub mod kernels;
pub mod traffic;

use bytemuck::{bytes_of, cast_slice};
use wgpu::util::DeviceExt;

use super::grid::SimGrid;
use super::layout::{Blast, CONTACT_GRANULAR, COUNTERS_BYTES, Particle, ParticleHistory, SimUniform, StepCounters, ZONE_COUNTED, ZoneRemovals};
use crate::compute::GpuReadError;
use crate::compute::constants::STEP_TILE;
use crate::compute::{WORKGROUP_SIZE, bind, dispatch, max_binding, storage, uniform_buffer};
use crate::sim::bodies::layout::{BodyImpulse, CouplingUniform, GpuBody};
use crate::sim::bodies::scene::BodyScene;
use crate::terrain::TerrainPlanes;
pub use cells::cell_table_len;
use cells::{CellSort, SortInputs};
use history::GpuHistory;
use kernels::Kernels;

/// Storage buffers the step kernel binds at once (the device must allow this many per stage).
pub const STEP_STORAGE_BUFFERS: u32 = 18;

/// Why the GPU simulation cannot be built as configured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GpuSimError {
    #[error("the adapter has no compute shaders")]
    NoCompute,
    #[error("the step kernel binds {needed} storage buffers; the device allows {max} per stage")]
    TooFewStorageBuffers { needed: u32, max: u32 },
    #[error("{what} needs {bytes} bytes in one buffer; the device allows {max}")]
    BufferTooLarge { what: &'static str, bytes: u64, max: u64 },
    #[error("invalid grid: {0}")]
    Grid(String),
    #[error(transparent)]
    Kernels(#[from] crate::compute::KernelError),
}

/// Bytes of GPU memory per particle slot (particles, sorted copy, the sort's per-slot buffers,
/// the tags in both orders), the cell table aside (see [`cell_table_len`]).
pub const fn bytes_per_particle() -> u64 {
    let particle = std::mem::size_of::<Particle>() as u64;
    2 * particle + cells::SORT_BYTES_PER_PARTICLE + 2 * TAG_BYTES
}

/// Bytes of a particle's tag (a u32 that follows it through the reorder).
pub const TAG_BYTES: u64 = std::mem::size_of::<u32>() as u64;

/// Bytes of GPU memory of the simulation state for `capacity` slots of `grid`: the per-slot
/// buffers and the cell table (the granular history, bodies and terrain aside).
pub fn state_bytes(grid: &SimGrid, capacity: u32) -> u64 {
    capacity as u64 * bytes_per_particle() + 4 * cell_table_len(grid, capacity) as u64
}

/// Bytes of GPU memory per particle slot for the granular law's history (two orders).
pub const fn history_bytes_per_particle() -> u64 {
    2 * history::ENTRY_BYTES
}

/// GPU buffers, pipelines and bind groups of the simulation for a fixed capacity and grid.
///
/// Invariants: after each substep `particles` holds every slot in grid order, removed ones last,
/// and the granular history's order `parity` the history (spin, contacts) of the live slots in
/// that order.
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
    /// The counting sort by cell: the cell table and the sorted values.
    pub cells: CellSort,
    pub counters: wgpu::Buffer,
    /// The flow depth field (u32 counts of `DEPTH_QUANTUM` per terrain cell, built while the
    /// friction law is depth-averaged; a placeholder until a terrain is uploaded).
    pub depth: wgpu::Buffer,
    /// The deposit of baked snow: u32 counts of `DEPTH_QUANTUM` m³ per terrain height sample
    /// (zeroed with each terrain upload; a placeholder before).
    pub deposit: wgpu::Buffer,
    /// The step's bind groups by history parity: `[p]` reads the history's order p, writes 1 − p.
    step_groups: Option<[wgpu::BindGroup; 2]>,
    /// The bake pass's bind groups by history parity: `[p]` reads the history's order p.
    bake_groups: Option<[wgpu::BindGroup; 2]>,
    /// Whether a bake pass ran since the deposit was last emptied (the step then reads it).
    deposit_laid: bool,
    /// Resistance areas: a drag coefficient per terrain cell (f32; zeroed with each terrain
    /// upload, a placeholder before), read while `resistance_laid`.
    pub resistance: wgpu::Buffer,
    resistance_laid: bool,
    /// The terrain's height samples (f32 bits), once uploaded.
    heights: Option<wgpu::Buffer>,
    /// The granular history (a [`ParticleHistory`] per slot), ping-ponged by the step; one entry
    /// each until the granular law is first used (see [`GpuSim::write_uniform`]).
    history: GpuHistory,
    /// Which order of `history` (and of `tags`) holds the latest.
    parity: usize,
    contact_model: u32,
    /// The rigid bodies the particles collide with (see [`GpuSim::upload_bodies`]).
    pub bodies: GpuBodies,
    /// Slots in use, as last written by [`GpuSim::write_uniform`].
    num_particles: u32,
    /// Whether `cells.cell_keys` holds the sort keys of the slots in use as a step wrote them
    /// (with the sort grid of those slots) and nothing has written the particles since: the next
    /// sort then counts them instead of hashing the particles.
    keys_kept: bool,
    /// Whether the uniform's law is depth-averaged: the hash then also clears the flow depth
    /// field around each particle, so every sort hashes.
    depth_averaged: bool,
    /// Particle tags (a u32 per slot, `tags[parity]` in the particles' order, 4 B per slot
    /// twice), with the carry pass's bind groups by parity. A substep of parity p writes the
    /// carried tags to `tags[1 - p]` last, so until then that buffer holds nothing: its sort
    /// puts each cell's slots in arrival order there ([`SortInputs::scratch`]).
    tags: ([wgpu::Buffer; 2], [wgpu::BindGroup; 2]),
}

impl GpuSim {
    /// Checks that `capacity` particles and `grid` fit the device, then allocates everything.
    pub fn new(device: &wgpu::Device, grid: SimGrid, capacity: u32) -> Result<Self, GpuSimError> {
        Self::with_dispatch_limit(device, grid, capacity, u32::MAX)
    }

    /// As [`GpuSim::new`], folding dispatches past `max_groups` workgroups per dimension (also
    /// capped by the device limit); tests use a small value to exercise the 2-D fold.
    pub fn with_dispatch_limit(device: &wgpu::Device, grid: SimGrid, capacity: u32, max_groups: u32) -> Result<Self, GpuSimError> {
        Self::build(device, None, grid, capacity, max_groups)
    }

    /// As [`GpuSim::new`] with pipelines compiled before ([`Kernels::new`] on the same device):
    /// a new capacity or grid then makes buffers only.
    pub fn with_kernels(device: &wgpu::Device, kernels: &Kernels, grid: SimGrid, capacity: u32) -> Result<Self, GpuSimError> {
        Self::build(device, Some(kernels), grid, capacity, u32::MAX)
    }

    fn build(device: &wgpu::Device, kernels: Option<&Kernels>, grid: SimGrid, capacity: u32, max_groups: u32) -> Result<Self, GpuSimError> {
        let limits = device.limits();
        let capacity = capacity.max(1);
        Self::supports(&limits, &grid, capacity, false)?;
        let particle_bytes = capacity as u64 * std::mem::size_of::<Particle>() as u64;
        let max_groups = max_groups.min(limits.max_compute_workgroups_per_dimension).max(1);
        let kernels = match kernels {
            Some(k) => k.clone(),
            None => Kernels::new(device)?,
        };
        let uniform = uniform_buffer(device, "avalanche sim uniform", &SimUniform::default());
        let particles = storage(device, "avalanche particles", particle_bytes, wgpu::BufferUsages::VERTEX);
        let sorted = storage(device, "avalanche sorted particles", particle_bytes, wgpu::BufferUsages::empty());
        let counters = storage(device, "avalanche counters", COUNTERS_BYTES, wgpu::BufferUsages::empty());
        let history = GpuHistory::placeholder(device);
        let depth = storage(device, "avalanche flow depth", 16, wgpu::BufferUsages::empty());
        let deposit = storage(device, "avalanche deposit", 16, wgpu::BufferUsages::empty());
        let resistance = storage(device, "avalanche resistance", 16, wgpu::BufferUsages::empty());
        let tag_bytes = capacity as u64 * TAG_BYTES;
        let tags = [
            storage(device, "avalanche particle tags a", tag_bytes, wgpu::BufferUsages::empty()),
            storage(device, "avalanche particle tags b", tag_bytes, wgpu::BufferUsages::empty()),
        ];
        let inputs = SortInputs { uniform: &uniform, particles: &particles, sorted: &sorted, depth: &depth, scratch: Self::sort_scratch(&tags) };
        let cells = CellSort::new(device, &kernels, &grid, capacity, &inputs);
        let carry = |p: usize| {
            bind(
                device,
                &kernels.carry_tags,
                &[(0, &uniform), (1, &cells.values), (2, &tags[p]), (3, &tags[1 - p]), (4, &sorted), (5, &particles), (6, &counters)],
            )
        };
        let carry_groups = [carry(0), carry(1)];
        Ok(Self {
            grid,
            capacity,
            max_groups,
            kernels,
            uniform,
            particles,
            sorted,
            cells,
            counters,
            depth,
            deposit,
            step_groups: None,
            bake_groups: None,
            deposit_laid: false,
            resistance,
            resistance_laid: false,
            heights: None,
            history,
            parity: 0,
            contact_model: 0,
            bodies: GpuBodies::new(device, 1, 1, 1),
            num_particles: 0,
            keys_kept: false,
            depth_averaged: false,
            tags: (tags, carry_groups),
        })
    }

    /// The sort's scratch by parity: the tags' order that the substep's carry writes last.
    fn sort_scratch(tags: &[wgpu::Buffer; 2]) -> [&wgpu::Buffer; 2] {
        [&tags[1], &tags[0]]
    }

    /// Uploads the terrain's heights (the step derives its collision planes from them, with the
    /// deposit, which starts empty); `Err` (and the previous terrain kept) if too large.
    pub fn upload_terrain(&mut self, device: &wgpu::Device, planes: &TerrainPlanes) -> Result<(), GpuSimError> {
        let bytes = (planes.heights.len() * 4) as u64;
        let max = max_binding(device);
        if bytes > max {
            return Err(GpuSimError::BufferTooLarge { what: "the terrain heights", bytes, max });
        }
        let buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("avalanche terrain heights"),
            contents: cast_slice(planes.heights.as_slice()),
            usage: wgpu::BufferUsages::STORAGE,
        });
        self.heights = Some(buffer);
        let cells = planes.cells.x as u64 * planes.cells.y as u64;
        self.depth = storage(device, "avalanche flow depth", cells * 4, wgpu::BufferUsages::empty());
        self.deposit = storage(device, "avalanche deposit", bytes, wgpu::BufferUsages::empty());
        self.deposit_laid = false;
        self.resistance = storage(device, "avalanche resistance", cells * 4, wgpu::BufferUsages::empty());
        self.resistance_laid = false;
        let scratch = Self::sort_scratch(&self.tags.0);
        let inputs = SortInputs { uniform: &self.uniform, particles: &self.particles, sorted: &self.sorted, depth: &self.depth, scratch };
        self.cells.bind(device, &self.kernels, &inputs);
        self.rebind_step(device);
        Ok(())
    }

    /// Uploads this frame's bodies, growing their buffers (and keeping the impulse sums) as needed;
    /// `Err` (and the previous bodies kept) if they do not fit one buffer.
    pub fn upload_bodies(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, scene: &BodyScene) -> Result<(), GpuSimError> {
        let max = max_binding(device);
        for (what, bytes) in [
            ("the bodies", (scene.bodies.len() * std::mem::size_of::<GpuBody>()) as u64),
            ("the body planes", std::mem::size_of_val(scene.planes.as_slice()) as u64),
            ("the body broad phase", scene.broad.len() as u64 * 4),
        ] {
            if bytes > max {
                return Err(GpuSimError::BufferTooLarge { what, bytes, max });
            }
        }
        let b = &self.bodies;
        let fits = scene.bodies.len() <= b.body_capacity && scene.planes.len() <= b.plane_capacity && scene.broad.len() <= b.broad_capacity;
        if !fits {
            let grown = GpuBodies::new(
                device,
                scene.bodies.len().max(2 * b.body_capacity),
                scene.planes.len().max(2 * b.plane_capacity),
                scene.broad.len().max(2 * b.broad_capacity),
            );
            let mut encoder = device.create_command_encoder(&Default::default());
            encoder.copy_buffer_to_buffer(&b.impulses, 0, &grown.impulses, 0, b.impulses.size());
            queue.submit([encoder.finish()]);
            self.bodies = grown;
            self.rebind_step(device);
        }
        self.bodies.write(queue, scene);
        Ok(())
    }

    fn rebind_step(&mut self, device: &wgpu::Device) {
        let Some(heights) = &self.heights else { return };
        let b = &self.bodies;
        let group = |p: usize| {
            bind(
                device,
                self.step_pipeline(),
                &[
                    (0, &self.uniform),
                    (1, &self.sorted),
                    (2, &self.cells.cell_start),
                    (3, &self.cells.cell_keys),
                    (4, heights),
                    (5, &self.particles),
                    (6, &self.counters),
                    (8, &b.uniform),
                    (9, &b.bodies),
                    (10, &b.planes),
                    (11, &b.broad),
                    (12, &b.impulses),
                    (13, &self.cells.values),
                    (14, &self.history.pages(p)[0]),
                    (15, &self.history.pages(1 - p)[0]),
                    (16, &self.depth),
                    (17, &self.deposit),
                    (18, &self.resistance),
                    (19, &self.history.pages(p)[1]),
                    (20, &self.history.pages(1 - p)[1]),
                ],
            )
        };
        self.step_groups = Some([group(0), group(1)]);
        let bake = |p: usize| {
            bind(
                device,
                &self.kernels.bake,
                &[
                    (0, &self.uniform),
                    (1, &self.particles),
                    (2, &self.history.pages(p)[0]),
                    (3, &self.deposit),
                    (4, &self.counters),
                    (5, heights),
                    (6, &self.tags.0[p]),
                    (7, &self.history.pages(p)[1]),
                ],
            )
        };
        self.bake_groups = Some([bake(0), bake(1)]);
    }

    /// Writes the resistance areas' coefficients, one per terrain cell (row-major, as the flow
    /// depth field), read by the depth-averaged laws from the next [`GpuSim::write_uniform`] on;
    /// all zero (or empty) lays none. Does nothing before a terrain is uploaded or when there are
    /// more coefficients than the terrain has cells (`HeadlessSim::set_resistance` checks the
    /// count exactly).
    pub fn write_resistance(&mut self, queue: &wgpu::Queue, coefficients: &[f32]) {
        if self.heights.is_none() || coefficients.len() as u64 * 4 > self.resistance.size() {
            return;
        }
        self.resistance_laid = coefficients.iter().any(|&c| c > 0.0);
        if self.resistance_laid {
            queue.write_buffer(&self.resistance, 0, cast_slice(coefficients));
        }
    }

    /// Writes the tags of slots `first..first + tags.len()`: a u32 per particle that follows it
    /// through every substep's reorder (0 until written).
    pub fn write_tags(&self, queue: &wgpu::Queue, first: u32, tags: &[u32]) {
        if !tags.is_empty() {
            queue.write_buffer(&self.tags.0[self.parity], first as u64 * TAG_BYTES, cast_slice(tags));
        }
    }

    /// The buffer holding the latest tags (`array<u32>`, one per slot in the particles' order).
    pub fn tags_buffer(&self) -> &wgpu::Buffer {
        &self.tags.0[self.parity]
    }

    /// Whether a device with `limits` runs `capacity` slots on `grid` (with the granular law's
    /// history where `granular`): compute, storage buffers per stage, the grid, and each buffer
    /// against the largest binding. `Err` names the first that fails.
    pub fn supports(limits: &wgpu::Limits, grid: &SimGrid, capacity: u32, granular: bool) -> Result<(), GpuSimError> {
        grid.validate().map_err(GpuSimError::Grid)?;
        if limits.max_compute_workgroups_per_dimension == 0 {
            return Err(GpuSimError::NoCompute);
        }
        if limits.max_storage_buffers_per_shader_stage < STEP_STORAGE_BUFFERS {
            return Err(GpuSimError::TooFewStorageBuffers { needed: STEP_STORAGE_BUFFERS, max: limits.max_storage_buffers_per_shader_stage });
        }
        Self::check_buffers(grid, capacity.max(1), granular, limits.max_storage_buffer_binding_size.min(limits.max_buffer_size))
    }

    /// The largest bindings of `capacity` slots on `grid` (the granular history too where
    /// `granular`) on a device whose bindings hold `max_binding` bytes: (what, bytes).
    pub fn largest_bindings(grid: &SimGrid, capacity: u32, granular: bool, max_binding: u64) -> [(&'static str, u64); 3] {
        let slots = capacity as u64;
        let history = if granular { history::page_slots(capacity, max_binding) as u64 * history::ENTRY_BYTES } else { 0 };
        [
            ("the particle array", slots * std::mem::size_of::<Particle>() as u64),
            ("the cell table", cell_table_len(grid, capacity) as u64 * 4),
            ("a page of the granular history", history),
        ]
    }

    /// [`GpuSim::largest_bindings`], each against `max_binding` bytes: `Err` names the first that
    /// does not fit.
    fn check_buffers(grid: &SimGrid, capacity: u32, granular: bool, max_binding: u64) -> Result<(), GpuSimError> {
        match Self::largest_bindings(grid, capacity, granular, max_binding).into_iter().find(|&(_, bytes)| bytes > max_binding) {
            Some((what, bytes)) => Err(GpuSimError::BufferTooLarge { what, bytes, max: max_binding }),
            None => Ok(()),
        }
    }

    /// The most particle slots a device with `limits` holds on `grid` (with the granular law's
    /// history where `granular`): one more is refused by [`GpuSim::new`] (or, for the history, by
    /// the first granular [`GpuSim::write_uniform`]).
    pub fn max_capacity(limits: &wgpu::Limits, grid: &SimGrid, granular: bool) -> u32 {
        let max = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        let fits = |c: u32| Self::check_buffers(grid, c, granular, max).is_ok();
        // Every buffer grows with the slots: bisect for the last that fits.
        let (mut lo, mut hi) = (0u32, u32::MAX);
        while lo < hi {
            let mid = lo + (hi - lo).div_ceil(2);
            if fits(mid) { lo = mid } else { hi = mid - 1 }
        }
        lo
    }

    /// Gives the granular history an entry per slot, once (in two pages, with the step that
    /// reads them, where one order overflows a binding); `Err` if a page does not fit one.
    fn allocate_history(&mut self, device: &wgpu::Device) -> Result<(), GpuSimError> {
        if self.history.is_allocated() {
            return Ok(());
        }
        let max = max_binding(device);
        Self::check_buffers(&self.grid, self.capacity, true, max)?;
        if history::page_slots(self.capacity, max) < self.capacity {
            self.kernels.paged_step(device)?;
        }
        self.history.allocate(device, self.capacity, max);
        self.rebind_step(device);
        Ok(())
    }

    /// The step that reads the granular history as it is laid out.
    #[allow(clippy::expect_used, reason = "`allocate_history` compiles the paged step before it pages the history")]
    fn step_pipeline(&self) -> &wgpu::ComputePipeline {
        self.kernels.step_for(self.history.is_paged(self.capacity)).expect("compiled with the pages")
    }

    /// Bytes of the simulation state as allocated: the particles, their sorted copy, the sort's
    /// buffers and the tags (what [`state_bytes`] accounts for; the granular history, bodies,
    /// terrain and small uniforms aside).
    pub fn allocated_state_bytes(&self) -> u64 {
        let tags: u64 = self.tags.0.iter().map(wgpu::Buffer::size).sum();
        self.particles.size() + self.sorted.size() + self.cells.allocated_bytes() + tags
    }

    /// The latest granular history of slots `0..slots` (at most the capacity) in the particles'
    /// order, as the buffers hold it (an empty entry keeps whatever ξ it had); all empty before
    /// the granular law is first used. Waits for the GPU.
    pub fn read_history(&self, device: &wgpu::Device, queue: &wgpu::Queue, slots: u32) -> Result<Vec<ParticleHistory>, GpuReadError> {
        let slots = slots.min(self.capacity);
        if !self.history.is_allocated() {
            return Ok(vec![ParticleHistory::default(); slots as usize]);
        }
        self.history.read(device, queue, self.parity, slots)
    }

    /// The simulation uniform (binding 0 of kernels that include common.wgsl).
    pub fn uniform_buffer(&self) -> &wgpu::Buffer {
        &self.uniform
    }

    pub fn has_terrain(&self) -> bool {
        self.step_groups.is_some()
    }

    pub fn num_particles(&self) -> u32 {
        self.num_particles
    }

    /// Writes particles into slots `first..first + len` (caller keeps within capacity), with no
    /// granular history.
    pub fn write_particles(&mut self, queue: &wgpu::Queue, first: u32, particles: &[Particle]) {
        debug_assert!(first as usize + particles.len() <= self.capacity as usize);
        if !particles.is_empty() {
            queue.write_buffer(&self.particles, first as u64 * std::mem::size_of::<Particle>() as u64, cast_slice(particles));
            self.history.mark_stale(first..first + particles.len() as u32);
            self.keys_kept = false;
        }
    }

    /// Writes the granular history of slots `0..history.len()` (in the particles' order, after a
    /// uniform with the granular law allocated it; otherwise nothing is written), so that those
    /// slots keep it instead of starting empty.
    pub fn write_history(&mut self, queue: &wgpu::Queue, history: &[ParticleHistory]) {
        let n = history.len().min(self.capacity as usize);
        self.history.write(queue, self.parity, &history[..n]);
    }

    /// Sets the removal counters and the zones' ([`ZoneRemovals`] by place, the rest zero): a
    /// restored run's.
    pub fn write_counters(&self, queue: &wgpu::Queue, counters: &StepCounters, zones: &[ZoneRemovals]) {
        queue.write_buffer(&self.counters, 0, bytes_of(counters));
        let mut places = vec![ZoneRemovals::default(); ZONE_COUNTED as usize];
        let n = zones.len().min(places.len());
        places[..n].copy_from_slice(&zones[..n]);
        queue.write_buffer(&self.counters, std::mem::size_of::<StepCounters>() as u64, cast_slice(&places));
    }

    /// Zeroes the removal counters, the zones' too.
    pub fn reset_counters(&self, queue: &wgpu::Queue) {
        self.write_counters(queue, &StepCounters::default(), &[]);
    }

    /// Writes this frame's uniform, with `n` slots in use, and the scan's size for `n`. The first
    /// uniform with the granular law allocates its history (the paper's law needs none, so it runs
    /// at capacities whose history would not fit a buffer); `Err`, and nothing written, if the
    /// history does not fit.
    pub fn write_uniform(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, uniform: &SimUniform, n: u32) -> Result<(), GpuSimError> {
        if uniform.contact_model == CONTACT_GRANULAR {
            self.allocate_history(device)?;
        }
        let n = n.min(self.capacity);
        let mut u = *uniform;
        u.num_particles = n;
        u.deposit_laid = self.deposit_laid as u32;
        u.resistance_laid = self.resistance_laid as u32;
        let sort_grid = self.grid.for_slots(n);
        u.grid_dims = sort_grid.dims.to_array();
        u.num_cells = sort_grid.num_cells();
        u.cell_size = self.grid.cell_size;
        queue.write_buffer(&self.uniform, 0, bytes_of(&u));
        if u.contact_model != self.contact_model {
            // Another law's entries (or none) are no history for this one.
            self.contact_model = u.contact_model;
            self.history.mark_stale(0..self.capacity);
        }
        self.depth_averaged = crate::sim::cpu::depth_averaged(&u);
        if n != self.num_particles {
            self.cells.set_len(queue, &self.grid, n);
            self.num_particles = n;
            // The sort grid follows the slots in use, and the new slots have no keys.
            self.keys_kept = false;
        }
        Ok(())
    }

    fn dispatch(&self, pass: &mut wgpu::ComputePass, pipeline: &wgpu::ComputePipeline, group: &wgpu::BindGroup, groups: u32) {
        dispatch(pass, pipeline, group, groups, self.max_groups);
    }

    /// The counting sort by cell and the reorder (everything before the force pass): clear the
    /// cell table, hash and count (or count the keys the last step wrote), scan the counts into
    /// first slots, scatter, stable order.
    pub fn encode_grid(&self, pass: &mut wgpu::ComputePass) {
        self.encode_sort(pass, self.keys_kept, self.parity);
    }

    /// The sort of a substep of `parity`.
    fn encode_sort(&self, pass: &mut wgpu::ComputePass, keys_kept: bool, parity: usize) {
        let n = self.num_particles;
        if n == 0 {
            return;
        }
        self.cells.encode(pass, &self.kernels, &self.grid, n, self.max_groups, keys_kept && !self.depth_averaged, parity);
    }

    /// Encodes this frame's blasts on the slots in use (before its substeps, after its new
    /// particles are written).
    pub fn encode_blasts(&mut self, device: &wgpu::Device, encoder: &mut wgpu::CommandEncoder, blasts: &[Blast]) {
        if blasts.is_empty() || self.num_particles == 0 {
            return;
        }
        // A blast can leave a velocity that is no longer finite, which changes the key.
        self.keys_kept = false;
        let buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("avalanche blasts"),
            contents: cast_slice(blasts),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let group = bind(device, &self.kernels.blast, &[(0, &self.uniform), (1, &self.particles), (2, &buffer)]);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("avalanche blasts"), timestamp_writes: None });
        self.dispatch(&mut pass, &self.kernels.blast, &group, self.num_particles.div_ceil(WORKGROUP_SIZE));
    }

    /// Encodes the bake pass (after a frame's substeps): particles at rest for the uniform's
    /// `bake_time` join the deposit and are removed. Only for the granular law, whose history
    /// keeps the rest times; does nothing with `bake_time` 0 or before a terrain is uploaded. The
    /// substeps read the deposit from the next [`GpuSim::write_uniform`] on.
    pub fn encode_bake(&mut self, encoder: &mut wgpu::CommandEncoder, uniform: &SimUniform) {
        let Some(groups) = &self.bake_groups else { return };
        if self.num_particles == 0 || !(uniform.bake_time > 0.0) || uniform.contact_model != CONTACT_GRANULAR || !self.history.is_allocated() {
            return;
        }
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("avalanche bake"), timestamp_writes: None });
        self.dispatch(&mut pass, &self.kernels.bake, &groups[self.parity], self.num_particles.div_ceil(WORKGROUP_SIZE));
        drop(pass);
        self.deposit_laid = true;
        // Baked particles are removed: their keys change.
        self.keys_kept = false;
    }

    /// Empties the deposit (the substeps stop reading it from the next uniform on).
    /// Writes the deposit's counts (a count per height sample of the uploaded terrain; other
    /// lengths are ignored), so that the step reads them as baked snow.
    pub fn write_deposit(&mut self, queue: &wgpu::Queue, counts: &[u32]) {
        if self.heights.is_none() || counts.len() as u64 * 4 > self.deposit.size() || counts.is_empty() {
            return;
        }
        queue.write_buffer(&self.deposit, 0, cast_slice(counts));
        self.deposit_laid = counts.iter().any(|&c| c > 0);
    }

    pub fn clear_deposit(&mut self, encoder: &mut wgpu::CommandEncoder) {
        encoder.clear_buffer(&self.deposit, 0, None);
        self.deposit_laid = false;
    }

    /// Encodes `substeps` full substeps. Does nothing before a terrain is uploaded.
    pub fn encode_substeps(&mut self, encoder: &mut wgpu::CommandEncoder, substeps: u32) {
        if self.step_groups.is_none() || self.num_particles == 0 || substeps == 0 {
            return;
        }
        self.history.clear_stale(encoder, self.parity, self.capacity);
        let Some(step_groups) = &self.step_groups else {
            return;
        };
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("avalanche substeps"), timestamp_writes: None });
        let mut parity = self.parity;
        let mut keys_kept = self.keys_kept;
        for _ in 0..substeps {
            self.encode_sort(&mut pass, keys_kept, parity);
            self.dispatch(&mut pass, self.step_pipeline(), &step_groups[parity], self.num_particles.div_ceil(STEP_TILE));
            self.dispatch(&mut pass, &self.kernels.carry_tags, &self.tags.1[parity], self.num_particles.div_ceil(WORKGROUP_SIZE));
            parity = 1 - parity;
            keys_kept = true;
        }
        drop(pass);
        self.parity = parity;
        self.keys_kept = true;
    }
}

/// The bodies' GPU buffers; `impulses` holds the sums since they were last taken.
pub struct GpuBodies {
    pub uniform: wgpu::Buffer,
    pub bodies: wgpu::Buffer,
    pub planes: wgpu::Buffer,
    pub broad: wgpu::Buffer,
    /// One [`BodyImpulse`] per body slot, as `atomic<i32>`s.
    pub impulses: wgpu::Buffer,
    body_capacity: usize,
    plane_capacity: usize,
    broad_capacity: usize,
    /// Bodies in the last upload.
    pub num_bodies: u32,
}

impl GpuBodies {
    fn new(device: &wgpu::Device, bodies: usize, planes: usize, broad: usize) -> Self {
        let none = wgpu::BufferUsages::empty();
        let body_bytes = std::mem::size_of::<GpuBody>() as u64;
        Self {
            uniform: uniform_buffer(device, "avalanche coupling uniform", &CouplingUniform::default()),
            bodies: storage(device, "avalanche bodies", bodies as u64 * body_bytes, none),
            planes: storage(device, "avalanche body planes", planes as u64 * std::mem::size_of::<bevy::math::Vec4>() as u64, none),
            broad: storage(device, "avalanche body broad phase", broad as u64 * 4, none),
            impulses: storage(device, "avalanche body impulses", bodies as u64 * std::mem::size_of::<BodyImpulse>() as u64, none),
            body_capacity: bodies,
            plane_capacity: planes,
            broad_capacity: broad,
            num_bodies: 0,
        }
    }

    fn write(&mut self, queue: &wgpu::Queue, scene: &BodyScene) {
        queue.write_buffer(&self.uniform, 0, bytes_of(&scene.uniform));
        for (buffer, bytes) in
            [(&self.bodies, cast_slice::<GpuBody, u8>(&scene.bodies)), (&self.planes, cast_slice(&scene.planes)), (&self.broad, cast_slice(&scene.broad))]
        {
            if !bytes.is_empty() {
                queue.write_buffer(buffer, 0, bytes);
            }
        }
        self.num_bodies = scene.uniform.num_bodies;
    }

    /// Bytes of impulse sums for the bodies of the last upload.
    pub fn impulse_bytes(&self) -> u64 {
        self.num_bodies as u64 * std::mem::size_of::<BodyImpulse>() as u64
    }

    /// Copies the impulse sums to `staging` (at `offset`) and zeroes them, in one encoder.
    pub fn take_impulses(&self, encoder: &mut wgpu::CommandEncoder, staging: &wgpu::Buffer, offset: u64) {
        let bytes = self.impulse_bytes();
        if bytes > 0 {
            encoder.copy_buffer_to_buffer(&self.impulses, 0, staging, offset, bytes);
            encoder.clear_buffer(&self.impulses, 0, Some(bytes));
        }
    }
}
