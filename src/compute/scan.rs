//! Multi-level exclusive prefix scan of u32s in place, reduce then scan (blocks of [`SCAN_BLOCK`]:
//! each level's block totals, scanned recursively, then each block scanned from its offset; every
//! element read twice and written once), used by the simulation's counting sort and the mesher's
//! compaction.

use bytemuck::{Pod, Zeroable, bytes_of};

use super::{DISPATCH_WGSL, KernelError, WORKGROUP_SIZE, bind, compile, dispatch, storage, uniform_buffer};

pub use super::constants::SCAN_BLOCK;

pub const SCAN_WGSL: &str = include_str!("scan.wgsl");

/// Workgroup storage the scan's kernels declare (`temp` and `totals` in scan.wgsl), the most of
/// any kernel of this crate (bytes).
pub const WORKGROUP_STORAGE_BYTES: u32 = (SCAN_BLOCK + WORKGROUP_SIZE) * 4;

/// The scan module: `(label, parts, entry points)`.
pub const MODULE: (&str, &[&str], &[&str]) = ("avalanche scan", &[DISPATCH_WGSL, SCAN_WGSL], &["reduce_blocks", "scan_blocks"]);

/// Per-level constants (one uniform per level); twin of `ScanUniform` in scan.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct ScanUniform {
    pub len: u32,
    /// 1 where the level's blocks start from offsets (every level below the top).
    pub offsets: u32,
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
    reduce_blocks: wgpu::ComputePipeline,
    scan_blocks: wgpu::ComputePipeline,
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
        let mut pipelines = compile(device, label, parts, entries, Default::default())?.into_iter();
        Ok(Self { reduce_blocks: pipelines.next().expect("reduce_blocks"), scan_blocks: pipelines.next().expect("scan_blocks") })
    }
}

pub struct PrefixScan {
    reduce_blocks: wgpu::ComputePipeline,
    scan_blocks: wgpu::ComputePipeline,
    /// Block sums of each level (the data buffer is level 0); kept alive for the bind groups.
    _sums: Vec<wgpu::Buffer>,
    uniforms: Vec<wgpu::Buffer>,
    /// Per level: (reduce_blocks, scan_blocks).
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
        let ScanKernels { reduce_blocks, scan_blocks } = kernels.clone();
        let levels = scan_levels(capacity);
        let sums: Vec<wgpu::Buffer> =
            levels.iter().map(|&len| storage(device, "avalanche scan block sums", len.div_ceil(SCAN_BLOCK) as u64 * 4, wgpu::BufferUsages::empty())).collect();
        let uniforms: Vec<wgpu::Buffer> = levels.iter().map(|_| uniform_buffer(device, "avalanche scan uniform", &ScanUniform::default())).collect();
        let groups = (0..levels.len())
            .map(|k| {
                let input = if k == 0 { data } else { &sums[k - 1] };
                let entries = [(0, &uniforms[k]), (1, input), (2, &sums[k])];
                (bind(device, &reduce_blocks, &entries), bind(device, &scan_blocks, &entries))
            })
            .collect();
        Self { reduce_blocks, scan_blocks, _sums: sums, uniforms, groups, len: 0 }
    }

    /// Sets how many elements the next scans cover (at most the capacity).
    pub fn set_len(&mut self, queue: &wgpu::Queue, len: u32) {
        if len == self.len {
            return;
        }
        let levels = scan_levels(len);
        for (k, (l, buffer)) in levels.iter().zip(&self.uniforms).enumerate() {
            let offsets = (k + 1 < levels.len()) as u32;
            queue.write_buffer(buffer, 0, bytes_of(&ScanUniform { len: *l, offsets, ..Default::default() }));
        }
        self.len = len;
    }

    /// Records the scan of the first `set_len` elements: each level's block totals up to the top
    /// level (one block), then each level's blocks scanned from their offsets, top down.
    pub fn encode(&self, pass: &mut wgpu::ComputePass, max_groups: u32) {
        let levels = scan_levels(self.len);
        let top = levels.len() - 1;
        for (group, &len) in self.groups.iter().zip(&levels[..top]) {
            dispatch(pass, &self.reduce_blocks, &group.0, len.div_ceil(SCAN_BLOCK), max_groups);
        }
        for k in (0..=top).rev() {
            dispatch(pass, &self.scan_blocks, &self.groups[k].1, levels[k].div_ceil(SCAN_BLOCK), max_groups);
        }
    }
}
