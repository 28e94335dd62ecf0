//! The counting sort by cell that orders the particles every substep (hash.wgsl, the prefix scan,
//! cells.wgsl): clear the cell table, hash and count (or count the keys the last step wrote),
//! scan the counts into each cell's first sorted slot, scatter, put each cell in stable order and
//! reorder the particles into it. Five dispatches where a radix sort of the cell ids took three or
//! more per 4-bit digit, and a table whose ranges are exact for every cell (no stale entries to
//! check), so a gather reads a row of three cells as one range.

use super::kernels::Kernels;
use crate::compute::scan::PrefixScan;
use crate::compute::{WORKGROUP_SIZE, bind, dispatch, storage};
use crate::sim::grid::SimGrid;

/// Entries (u32) of the cell table for `particles` slots of `grid` (which sorts them in
/// [`SimGrid::for_slots`]): a count, then first sorted slot, per cell; a removed count per tile of
/// [`WORKGROUP_SIZE`] slots; the total. It grows with `particles`, so the table for the capacity
/// is the largest.
pub fn cell_table_len(grid: &SimGrid, particles: u32) -> u32 {
    grid.for_slots(particles).num_cells() + particles.div_ceil(WORKGROUP_SIZE) + 1
}

/// Bytes per particle slot of the sort's own buffers (cell key, and the rank that the sorted value
/// replaces). The scatter's output, a slot per particle too, lies in the tags' spare order
/// ([`SortInputs::scratch`]).
pub const SORT_BYTES_PER_PARTICLE: u64 = 2 * 4;

/// What the sort binds besides its own buffers.
pub struct SortInputs<'a> {
    pub uniform: &'a wgpu::Buffer,
    /// The canonical particles, read in the previous order.
    pub particles: &'a wgpu::Buffer,
    /// The reorder target.
    pub sorted: &'a wgpu::Buffer,
    /// The flow depth field, cleared and summed on the way.
    pub depth: &'a wgpu::Buffer,
    /// By the parity of the substep that sorts: a buffer of a u32 per slot that nothing holds
    /// from before the sort's scatter until after its ordering, which put the live slots of each
    /// cell in arrival order there (the tags' order that the substep's tag carry writes, see
    /// `GpuSim::tags`).
    pub scratch: [&'a wgpu::Buffer; 2],
}

/// The counting sort's buffers and bind groups (one owner: [`super::GpuSim`]).
pub struct CellSort {
    /// Per slot of the previous order: its cell, or the dead key when removed (written by the
    /// hash, or by the step for the next substep).
    pub cell_keys: wgpu::Buffer,
    /// Per slot of the previous order, from the hash to the scatter: its arrival rank in its
    /// cell. Then, from the ordering to the next hash (the step reads it): per sorted slot, the
    /// slot it had in the previous order. One buffer, as the two are never needed at once.
    pub values: wgpu::Buffer,
    /// The cell table ([`cell_table_len`] entries): counts after the hash, each cell's first sorted
    /// slot after the scan (cell c holds `cell_start[c]..cell_start[c + 1]`).
    pub cell_start: wgpu::Buffer,
    scan: PrefixScan,
    clear: wgpu::BindGroup,
    hash: wgpu::BindGroup,
    count: wgpu::BindGroup,
    /// By parity (the scratch each writes or reads, see [`SortInputs::scratch`]).
    scatter: [wgpu::BindGroup; 2],
    order: [wgpu::BindGroup; 2],
}

impl CellSort {
    /// Buffers for up to `capacity` slots of `grid` (the caller checks that the table fits one
    /// binding).
    pub fn new(device: &wgpu::Device, kernels: &Kernels, grid: &SimGrid, capacity: u32, inputs: &SortInputs) -> Self {
        let per_slot = |name| storage(device, name, capacity as u64 * 4, wgpu::BufferUsages::empty());
        let table_len = cell_table_len(grid, capacity);
        let cell_start = storage(device, "avalanche cell table", table_len as u64 * 4, wgpu::BufferUsages::empty());
        let cell_keys = per_slot("avalanche cell keys");
        let values = per_slot("avalanche cell ranks, then sorted values");
        let u = inputs.uniform;
        let clear = bind(device, &kernels.clear_cells, &[(0, u), (5, &cell_start)]);
        let scatter = inputs.scratch.map(|scratch| bind(device, &kernels.scatter, &[(0, u), (1, &cell_keys), (2, &values), (5, &cell_start), (6, scratch)]));
        let count = bind(device, &kernels.count_keys, &[(0, u), (2, &cell_keys), (3, &values), (5, &cell_start)]);
        let scan = PrefixScan::with_kernels(device, &kernels.scan, &cell_start, table_len);
        // Placeholders until `bind` below.
        let (hash, order) = (clear.clone(), [clear.clone(), clear.clone()]);
        let mut sort = Self { cell_keys, values, cell_start, scan, clear, hash, count, scatter, order };
        sort.bind(device, kernels, inputs);
        sort
    }

    /// (Re)makes the bind groups that read `inputs` (the flow depth field is replaced with the
    /// terrain).
    pub fn bind(&mut self, device: &wgpu::Device, kernels: &Kernels, inputs: &SortInputs) {
        let (u, table) = (inputs.uniform, &self.cell_start);
        self.hash = bind(device, &kernels.hash, &[(0, u), (1, inputs.particles), (2, &self.cell_keys), (3, &self.values), (4, inputs.depth), (5, table)]);
        self.order = inputs.scratch.map(|scratch| {
            bind(
                device,
                &kernels.order_cells,
                &[(0, u), (1, &self.cell_keys), (3, inputs.particles), (4, inputs.sorted), (5, table), (6, scratch), (7, inputs.depth), (8, &self.values)],
            )
        });
    }

    /// Bytes of the sort's buffers as allocated (what [`SORT_BYTES_PER_PARTICLE`] and
    /// [`cell_table_len`] account for; the scratch is the caller's).
    pub fn allocated_bytes(&self) -> u64 {
        [&self.cell_keys, &self.values, &self.cell_start].iter().map(|b| b.size()).sum()
    }

    /// Sets the slots of the simulation's `grid` the next sorts cover.
    pub fn set_len(&mut self, queue: &wgpu::Queue, grid: &SimGrid, particles: u32) {
        self.scan.set_len(queue, cell_table_len(grid, particles));
    }

    /// Records one sort of `particles` slots of the simulation's `grid`; the kernels sort in
    /// `grid.for_slots(particles)`, whose dims the uniform carries. With `kept_keys` it counts the
    /// keys in `cell_keys` (the caller knows them to be the particles' own) instead of hashing the
    /// particles. `parity` is the sorting substep's (which scratch it uses).
    #[allow(clippy::too_many_arguments)]
    pub fn encode(&self, pass: &mut wgpu::ComputePass, kernels: &Kernels, grid: &SimGrid, particles: u32, max_groups: u32, kept_keys: bool, parity: usize) {
        let groups = particles.div_ceil(WORKGROUP_SIZE);
        dispatch(pass, &kernels.clear_cells, &self.clear, cell_table_len(grid, particles).div_ceil(WORKGROUP_SIZE), max_groups);
        if kept_keys {
            dispatch(pass, &kernels.count_keys, &self.count, groups, max_groups);
        } else {
            dispatch(pass, &kernels.hash, &self.hash, groups, max_groups);
        }
        self.scan.encode(pass, max_groups);
        dispatch(pass, &kernels.scatter, &self.scatter[parity], groups, max_groups);
        dispatch(pass, &kernels.order_cells, &self.order[parity], groups, max_groups);
    }
}
