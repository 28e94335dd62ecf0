//! Compiles the WGSL kernels. Each module is its pass file prefixed with the shared
//! `dispatch.wgsl` (and `common.wgsl` where it reads the simulation uniform).

use std::sync::{Arc, OnceLock};

use crate::compute::constants::{STAGE_KEYS, STAGED_SLOTS};
use crate::compute::scan::ScanKernels;
use crate::compute::{DISPATCH_WGSL, KernelError, compile};

pub const COMMON_WGSL: &str = concat!(include_str!("../particle.wgsl"), "\n", include_str!("common.wgsl"));
pub const HASH_WGSL: &str = include_str!("hash.wgsl");
pub const CELLS_WGSL: &str = include_str!("cells.wgsl");
pub const GRID_WGSL: &str = include_str!("grid.wgsl");
pub const STAGE_WGSL: &str = include_str!("stage.wgsl");
pub const FORCES_WGSL: &str = include_str!("forces.wgsl");
pub const TERRAIN_WGSL: &str = include_str!("terrain.wgsl");
pub const INTEGRATE_WGSL: &str = include_str!("integrate.wgsl");
pub const BLAST_WGSL: &str = include_str!("blast.wgsl");
pub const BAKE_WGSL: &str = include_str!("bake.wgsl");
pub const TAGS_WGSL: &str = include_str!("tags.wgsl");
pub const ZONES_WGSL: &str = include_str!("zones.wgsl");
pub use crate::sim::bodies::BODIES_WGSL;

/// Workgroup storage the staging step keeps (bytes): the staged positions, and per key its
/// bounds, its shift and a run (stage.wgsl's workgroup variables), with two counts.
pub const STAGING_WORKGROUP_BYTES: u32 = STAGED_SLOTS * 16 + STAGE_KEYS * (4 + 4 + 4 + 8) + 8;

/// The source of each compiled module: `(label, parts, entry points)`.
pub const MODULES: [(&str, &[&str], &[&str]); 6] = [
    ("avalanche hash", &[DISPATCH_WGSL, COMMON_WGSL, HASH_WGSL], &["clear_cells", "hash", "count_keys"]),
    ("avalanche cells", &[DISPATCH_WGSL, COMMON_WGSL, CELLS_WGSL], &["scatter", "order_cells"]),
    ("avalanche step", &[DISPATCH_WGSL, COMMON_WGSL, GRID_WGSL, STAGE_WGSL, FORCES_WGSL, TERRAIN_WGSL, BODIES_WGSL, INTEGRATE_WGSL], &["step"]),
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
    /// Whether the step stages its tiles' candidates in workgroup memory (stage.wgsl).
    pub stages: bool,
    /// The step for a granular history in two pages, once a simulation needed it.
    paged_step: Arc<OnceLock<wgpu::ComputePipeline>>,
}

impl Kernels {
    /// Compiles every module; the first the device refuses is the error. The step stages its
    /// candidates except on a CPU adapter (lavapipe), where one thread runs a whole workgroup
    /// and the staging only adds copies, atomics and barriers (measured on lavapipe: 1.5–1.7×
    /// the substep).
    pub fn new(device: &wgpu::Device) -> Result<Self, KernelError> {
        Self::with_staging(device, Self::stages_on(device))
    }

    /// Whether [`Kernels::new`] makes a step that stages on `device`: unless it is a CPU adapter
    /// or its workgroup storage is below [`STAGING_WORKGROUP_BYTES`].
    pub fn stages_on(device: &wgpu::Device) -> bool {
        device.adapter_info().device_type != wgpu::DeviceType::Cpu && device.limits().max_compute_workgroup_storage_size >= STAGING_WORKGROUP_BYTES
    }

    /// [`Kernels::new`] with the step staging its candidates or not, whatever the adapter; staging
    /// on a device with too little workgroup storage is an error naming the step.
    #[allow(clippy::expect_used, reason = "`compile` makes one pipeline per entry point of a constant list")]
    pub fn with_staging(device: &wgpu::Device, stages: bool) -> Result<Self, KernelError> {
        // wgpu does not check workgroup storage against the limit: a driver would fail unseen.
        let max = device.limits().max_compute_workgroup_storage_size;
        if stages && max < STAGING_WORKGROUP_BYTES {
            let message = format!("staging needs {STAGING_WORKGROUP_BYTES} bytes of workgroup storage; the device allows {max}");
            return Err(KernelError { label: "avalanche step".into(), message });
        }
        let staging = Self::step_constants(stages, false);
        let options = |parts: &[&str]| match parts.contains(&STAGE_WGSL) {
            true => Self::step_options(&staging),
            false => Default::default(),
        };
        let compiled = MODULES.iter().map(|(label, parts, entries)| compile(device, label, parts, entries, options(parts))).collect::<Result<Vec<_>, _>>()?;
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
            stages,
            paged_step: Arc::default(),
        })
    }

    /// The step's pipeline constants: whether it stages its candidates and whether it reads a
    /// granular history in two pages (see `super::history`).
    fn step_constants(stages: bool, paged: bool) -> [(&'static str, f64); 2] {
        [("STAGE_CANDIDATES", f64::from(u8::from(stages))), ("HISTORY_PAGED", f64::from(u8::from(paged)))]
    }

    /// The step's compilation options with `constants`: it initializes all the workgroup memory
    /// it reads, so it skips the zeroing (15 KiB a workgroup).
    fn step_options<'a>(constants: &'a [(&'static str, f64)]) -> wgpu::PipelineCompilationOptions<'a> {
        wgpu::PipelineCompilationOptions { constants, zero_initialize_workgroup_memory: false }
    }

    /// The step for a granular history in one binding, or in two pages once
    /// [`Kernels::paged_step`] compiled it (`None` before).
    pub fn step_for(&self, paged: bool) -> Option<&wgpu::ComputePipeline> {
        if paged { self.paged_step.get() } else { Some(&self.step) }
    }

    /// The step for a granular history in two pages, compiled the first time it is asked for (a
    /// capacity whose history overflows a binding; the other capacities never pay for it).
    #[allow(clippy::expect_used, reason = "the step's module (the one with the staging) is in `MODULES`, with one entry point")]
    pub fn paged_step(&self, device: &wgpu::Device) -> Result<&wgpu::ComputePipeline, KernelError> {
        if let Some(step) = self.paged_step.get() {
            return Ok(step);
        }
        let (label, parts, entries) = MODULES.iter().find(|(_, parts, _)| parts.contains(&STAGE_WGSL)).expect("the step's module");
        let constants = Self::step_constants(self.stages, true);
        let step = compile(device, label, parts, entries, Self::step_options(&constants))?.pop().expect("the step");
        Ok(self.paged_step.get_or_init(|| step))
    }
}
