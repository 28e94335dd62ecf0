//! Compiles the WGSL kernels. Each module is its pass file prefixed with the shared
//! `dispatch.wgsl` (and `common.wgsl` where it reads the simulation uniform).

use crate::compute::scan::ScanKernels;
use crate::compute::{DISPATCH_WGSL, KernelError, compile};

pub const COMMON_WGSL: &str = concat!(include_str!("../particle.wgsl"), "\n", include_str!("common.wgsl"));
pub const HASH_WGSL: &str = include_str!("hash.wgsl");
pub const CELLS_WGSL: &str = include_str!("cells.wgsl");
pub const GRID_WGSL: &str = include_str!("grid.wgsl");
pub const FORCES_WGSL: &str = include_str!("forces.wgsl");
pub const TERRAIN_WGSL: &str = include_str!("terrain.wgsl");
pub const INTEGRATE_WGSL: &str = include_str!("integrate.wgsl");
pub const BLAST_WGSL: &str = include_str!("blast.wgsl");
pub const BAKE_WGSL: &str = include_str!("bake.wgsl");
pub const TAGS_WGSL: &str = include_str!("tags.wgsl");
pub const ZONES_WGSL: &str = include_str!("zones.wgsl");
pub use crate::sim::bodies::BODIES_WGSL;

/// The source of each compiled module: `(label, parts, entry points)`.
pub const MODULES: [(&str, &[&str], &[&str]); 6] = [
    ("avalanche hash", &[DISPATCH_WGSL, COMMON_WGSL, HASH_WGSL], &["clear_cells", "hash", "count_keys"]),
    ("avalanche cells", &[DISPATCH_WGSL, COMMON_WGSL, CELLS_WGSL], &["scatter", "order_cells"]),
    ("avalanche step", &[DISPATCH_WGSL, COMMON_WGSL, GRID_WGSL, FORCES_WGSL, TERRAIN_WGSL, BODIES_WGSL, INTEGRATE_WGSL], &["step"]),
    ("avalanche blast", &[DISPATCH_WGSL, COMMON_WGSL, BLAST_WGSL], &["blast"]),
    ("avalanche bake", &[DISPATCH_WGSL, COMMON_WGSL, ZONES_WGSL, BAKE_WGSL], &["bake"]),
    ("avalanche tags", &[DISPATCH_WGSL, COMMON_WGSL, ZONES_WGSL, TAGS_WGSL], &["carry_tags"]),
];

/// Every compute pipeline of the simulation, with layouts derived from the shaders: compiled once
/// per device (at `RenderStartup` in an app) and shared by every [`super::GpuSim`] made on it.
#[derive(Clone)]
pub struct Kernels {
    pub clear_cells: wgpu::ComputePipeline,
    pub hash: wgpu::ComputePipeline,
    pub count_keys: wgpu::ComputePipeline,
    pub scatter: wgpu::ComputePipeline,
    pub order_cells: wgpu::ComputePipeline,
    pub step: wgpu::ComputePipeline,
    pub blast: wgpu::ComputePipeline,
    pub bake: wgpu::ComputePipeline,
    pub carry_tags: wgpu::ComputePipeline,
    pub scan: ScanKernels,
}

impl Kernels {
    /// Compiles every module; the first the device refuses is the error.
    #[allow(clippy::expect_used, reason = "`compile` makes one pipeline per entry point of a constant list")]
    pub fn new(device: &wgpu::Device) -> Result<Self, KernelError> {
        let compiled = MODULES.iter().map(|(label, parts, entries)| compile(device, label, parts, entries)).collect::<Result<Vec<_>, _>>()?;
        let mut it = compiled.into_iter().flatten();
        let mut next = || it.next().expect("one pipeline per entry point");
        Ok(Self {
            clear_cells: next(),
            hash: next(),
            count_keys: next(),
            scatter: next(),
            order_cells: next(),
            step: next(),
            blast: next(),
            bake: next(),
            carry_tags: next(),
            scan: ScanKernels::new(device)?,
        })
    }
}
