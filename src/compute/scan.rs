//! Multi-level exclusive prefix scan of u32s in place (blocks of [`SCAN_BLOCK`]; block sums scanned
//! recursively, then added back), used by the simulation's counting sort and the mesher's compaction.

use bytemuck::{Pod, Zeroable, bytes_of};

use super::{DISPATCH_WGSL, KernelError, WORKGROUP_SIZE, bind, compile, dispatch, storage, uniform_buffer};

pub use super::constants::SCAN_BLOCK;

pub const SCAN_WGSL: &str = include_str!("scan.wgsl");

/// Workgroup storage the scan's kernels declare (`temp` and `totals` in scan.wgsl), the most of
/// any kernel of this crate (bytes).
pub const WORKGROUP_STORAGE_BYTES: u32 = (SCAN_BLOCK + WORKGROUP_SIZE) * 4;

/// The scan module: `(label, parts, entry points)`.
pub const MODULE: (&str, &[&str], &[&str]) = ("avalanche scan", &[DISPATCH_WGSL, SCAN_WGSL], &["scan_blocks", "add_block_sums"]);

/// Per-level constants (one uniform per level); twin of `ScanUniform` in scan.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct ScanUniform {
    pub len: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// Element counts of each level for `len` elements: level k+1 holds level k's block sums.
pub fn scan_levels(len: u32) -> Vec<u32> {
    let mut levels = vec![len.max(1)];
    let mut top = len.max(1);
    while top > SCAN_BLOCK {
        top = top.div_ceil(SCAN_BLOCK);
        levels.push(top);
    }
    levels
}

/// A prefix scan over a caller's buffer of up to `capacity` u32s.
/// The scan's two pipelines; compiled once per device and shared by every [`PrefixScan`].
#[derive(Clone)]
pub struct ScanKernels {
    scan_blocks: wgpu::ComputePipeline,
    add_block_sums: wgpu::ComputePipeline,
}

impl ScanKernels {
    /// Compiles the scan's module.
    #[allow(clippy::expect_used, reason = "`compile` makes one pipeline per entry point of a constant list")]
    pub fn new(device: &wgpu::Device) -> Result<Self, KernelError> {
        let (label, parts, entries) = MODULE;
        // wgpu does not check workgroup storage against the limit: a driver would fail unseen.
        let (needed, max) = (WORKGROUP_STORAGE_BYTES, device.limits().max_compute_workgroup_storage_size);
        if needed > max {
            return Err(KernelError { label: label.into(), message: format!("needs {needed} bytes of workgroup storage; the device allows {max}") });
        }
        let mut pipelines = compile(device, label, parts, entries)?.into_iter();
        Ok(Self { scan_blocks: pipelines.next().expect("scan_blocks"), add_block_sums: pipelines.next().expect("add_block_sums") })
    }
}

pub struct PrefixScan {
    scan_blocks: wgpu::ComputePipeline,
    add_block_sums: wgpu::ComputePipeline,
    /// Block sums of each level (the data buffer is level 0); kept alive for the bind groups.
    _sums: Vec<wgpu::Buffer>,
    uniforms: Vec<wgpu::Buffer>,
    /// Per level: (scan_blocks, add_block_sums).
    groups: Vec<(wgpu::BindGroup, wgpu::BindGroup)>,
    len: u32,
}

impl PrefixScan {
    /// A scan of up to `capacity` elements of `data`, compiling its pipelines.
    pub fn new(device: &wgpu::Device, data: &wgpu::Buffer, capacity: u32) -> Result<Self, KernelError> {
        Ok(Self::with_kernels(device, &ScanKernels::new(device)?, data, capacity))
    }

    /// A scan of up to `capacity` elements of `data` with compiled `kernels`.
    pub fn with_kernels(device: &wgpu::Device, kernels: &ScanKernels, data: &wgpu::Buffer, capacity: u32) -> Self {
        let ScanKernels { scan_blocks, add_block_sums } = kernels.clone();
        let levels = scan_levels(capacity);
        let sums: Vec<wgpu::Buffer> =
            levels.iter().map(|&len| storage(device, "avalanche scan block sums", len.div_ceil(SCAN_BLOCK) as u64 * 4, wgpu::BufferUsages::empty())).collect();
        let uniforms: Vec<wgpu::Buffer> = levels.iter().map(|_| uniform_buffer(device, "avalanche scan uniform", &ScanUniform::default())).collect();
        let groups = (0..levels.len())
            .map(|k| {
                let input = if k == 0 { data } else { &sums[k - 1] };
                let entries = [(0, &uniforms[k]), (1, input), (2, &sums[k])];
                (bind(device, &scan_blocks, &entries), bind(device, &add_block_sums, &entries))
            })
            .collect();
        Self { scan_blocks, add_block_sums, _sums: sums, uniforms, groups, len: 0 }
    }

    /// Sets how many elements the next scans cover (at most the capacity).
    pub fn set_len(&mut self, queue: &wgpu::Queue, len: u32) {
        if len == self.len {
            return;
        }
        for (l, buffer) in scan_levels(len).iter().zip(&self.uniforms) {
            queue.write_buffer(buffer, 0, bytes_of(&ScanUniform { len: *l, ..Default::default() }));
        }
        self.len = len;
    }

    /// Records the scan of the first `set_len` elements.
    pub fn encode(&self, pass: &mut wgpu::ComputePass, max_groups: u32) {
        let levels = scan_levels(self.len);
        for (k, &l) in levels.iter().enumerate() {
            dispatch(pass, &self.scan_blocks, &self.groups[k].0, l.div_ceil(SCAN_BLOCK), max_groups);
        }
        for k in (0..levels.len() - 1).rev() {
            dispatch(pass, &self.add_block_sums, &self.groups[k].1, levels[k].div_ceil(WORKGROUP_SIZE), max_groups);
        }
    }
}
