//! Compiles the WGSL kernels. Each module is its pass file prefixed with the shared
//! `dispatch.wgsl` (and `common.wgsl` where it reads the simulation uniform).

use std::borrow::Cow;

pub const DISPATCH_WGSL: &str = include_str!("dispatch.wgsl");
pub const COMMON_WGSL: &str = include_str!("common.wgsl");
pub const HASH_WGSL: &str = include_str!("hash.wgsl");
pub const SORT_WGSL: &str = include_str!("sort.wgsl");
pub const SCAN_WGSL: &str = include_str!("scan.wgsl");
pub const CELLS_WGSL: &str = include_str!("cells.wgsl");
pub const FORCES_WGSL: &str = include_str!("forces.wgsl");
pub const TERRAIN_WGSL: &str = include_str!("terrain.wgsl");
pub const INTEGRATE_WGSL: &str = include_str!("integrate.wgsl");

/// The source of each compiled module: `(label, parts, entry points)`.
pub const MODULES: [(&str, &[&str], &[&str]); 5] = [
    ("avalanche hash", &[DISPATCH_WGSL, COMMON_WGSL, HASH_WGSL], &["hash"]),
    ("avalanche sort", &[DISPATCH_WGSL, SORT_WGSL], &["count", "scatter"]),
    ("avalanche scan", &[DISPATCH_WGSL, SCAN_WGSL], &["scan_blocks", "add_block_sums"]),
    ("avalanche cells", &[DISPATCH_WGSL, COMMON_WGSL, CELLS_WGSL], &["find_cells"]),
    (
        "avalanche step",
        &[DISPATCH_WGSL, COMMON_WGSL, FORCES_WGSL, TERRAIN_WGSL, INTEGRATE_WGSL],
        &["step"],
    ),
];

/// Concatenates a module's parts into one WGSL source.
pub fn module_source(parts: &[&str]) -> String {
    parts.join("\n")
}

/// Every compute pipeline of the simulation, with layouts derived from the shaders.
pub struct Kernels {
    pub hash: wgpu::ComputePipeline,
    pub count: wgpu::ComputePipeline,
    pub scatter: wgpu::ComputePipeline,
    pub scan_blocks: wgpu::ComputePipeline,
    pub add_block_sums: wgpu::ComputePipeline,
    pub find_cells: wgpu::ComputePipeline,
    pub step: wgpu::ComputePipeline,
}

impl Kernels {
    pub fn new(device: &wgpu::Device) -> Self {
        let mut pipelines = Vec::new();
        for (label, parts, entries) in MODULES {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(Cow::Owned(module_source(parts))),
            });
            for entry in entries {
                pipelines.push(device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(entry),
                    layout: None,
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: None,
                }));
            }
        }
        let mut it = pipelines.into_iter();
        let mut next = || it.next().expect("one pipeline per entry point");
        Self {
            hash: next(),
            count: next(),
            scatter: next(),
            scan_blocks: next(),
            add_block_sums: next(),
            find_cells: next(),
            step: next(),
        }
    }
}
