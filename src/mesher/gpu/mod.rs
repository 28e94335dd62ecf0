//! The GPU mesher, after NVIDIA's marching-cubes sample: window → bricks near the snow → field →
//! classify → scan → compact → generate (indirect dispatch) → indirect draw arguments, all in one
//! compute pass. The field is splatted from the particles; clearing and finishing it, classify
//! and compact run one workgroup a listed brick of [`MESHER_BRICK`]³ samples, so their cost
//! follows the snow, not the window; what remains per brick of the window is a few words.
//! Nothing is read back: the vertex count for the draw is written by the GPU.
//!
//! Internal, hidden from the documentation: the building blocks this crate's tests, benchmark and
//! scenario runner drive directly; not a stable API.

use bytemuck::{bytes_of, cast_slice};
use wgpu::util::DeviceExt;

use super::field::MesherUniform;
use super::tables::case_tables;
use crate::compute::scan::{PrefixScan, ScanKernels};
use crate::compute::{DISPATCH_WGSL, KernelError, WORKGROUP_SIZE, bind, compile, dispatch, max_binding, storage, uniform_buffer};
use crate::sim::gpu::GpuSim;
use crate::sim::gpu::kernels::COMMON_WGSL;

pub const SURFACE_WGSL: &str = include_str!("surface.wgsl");
pub const WINDOW_WGSL: &str = include_str!("window.wgsl");
pub const BRICKS_WGSL: &str = include_str!("bricks.wgsl");
pub const LISTED_WGSL: &str = include_str!("listed.wgsl");
pub const FIELD_WGSL: &str = include_str!("field.wgsl");
pub const VOXELS_WGSL: &str = include_str!("voxels.wgsl");
pub const GENERATE_WGSL: &str = include_str!("generate.wgsl");

/// The mesher's modules: `(label, parts, entry points)`.
pub const MODULES: [(&str, &[&str], &[&str]); 5] = [
    (
        "mesher window",
        &[DISPATCH_WGSL, COMMON_WGSL, SURFACE_WGSL, WINDOW_WGSL],
        &["reset_bounds", "accumulate_bounds", "place_window", "age_bricks", "mark_bricks"],
    ),
    ("mesher bricks", &[DISPATCH_WGSL, SURFACE_WGSL, BRICKS_WGSL], &["list_bricks", "place_bricks"]),
    ("mesher field", &[DISPATCH_WGSL, COMMON_WGSL, SURFACE_WGSL, LISTED_WGSL, FIELD_WGSL], &["clear_field", "splat_field", "finish_field"]),
    ("mesher voxels", &[DISPATCH_WGSL, SURFACE_WGSL, LISTED_WGSL, VOXELS_WGSL], &["classify", "compact", "finish"]),
    ("mesher generate", &[DISPATCH_WGSL, SURFACE_WGSL, GENERATE_WGSL], &["generate"]),
];

/// Word offsets in the state buffer (shared with surface.wgsl).
pub use crate::compute::constants::{
    BRICK_ARGS_LISTED, BRICK_NEAR, BRICK_WAS_NEAR, MESHER_BRICK, STATE_ACTIVE, STATE_DISPATCH, STATE_DRAW, STATE_ORIGIN, STATE_TRIANGLES,
};
/// Words of the state buffer.
pub const STATE_WORDS: usize = 24;

// A per-brick pass gives each thread of its workgroup the same whole number of a brick's voxels.
const _: () = assert!(MESHER_BRICK.pow(3).is_multiple_of(WORKGROUP_SIZE) && MESHER_BRICK.pow(3) >= WORKGROUP_SIZE);

/// Bytes of one surface vertex.
pub const VERTEX_BYTES: u64 = 32;

/// Why the mesher cannot be built as configured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the mesher's {what} needs {bytes} bytes in one buffer; the device allows {max}")]
pub struct MesherTooLarge {
    pub what: &'static str,
    pub bytes: u64,
    pub max: u64,
}

/// Why a mesher could not be made on its own ([`GpuMesher::new`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MesherError {
    #[error(transparent)]
    TooLarge(#[from] MesherTooLarge),
    #[error(transparent)]
    Kernels(#[from] KernelError),
}

/// The mesher's pipelines: compiled once per device (at `RenderStartup` in an app) and shared by
/// every [`GpuMesher`] made on it.
#[derive(Clone)]
pub struct MesherKernels {
    pipelines: Vec<wgpu::ComputePipeline>,
    scan: ScanKernels,
}

impl MesherKernels {
    /// Compiles the mesher's modules and the prefix scan.
    pub fn new(device: &wgpu::Device) -> Result<Self, KernelError> {
        let pipelines =
            MODULES.iter().map(|(label, parts, entries)| compile(device, label, parts, entries, Default::default())).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { pipelines: pipelines.into_iter().flatten().collect(), scan: ScanKernels::new(device)? })
    }
}

/// Buffers, pipelines and bind groups for one sample-grid size, bound to one [`GpuSim`].
pub struct GpuMesher {
    pub uniform: MesherUniform,
    uniform_buffer: wgpu::Buffer,
    /// Field samples, x fastest.
    pub field: wgpu::Buffer,
    pub voxel_case: wgpu::Buffer,
    pub voxel_triangles: wgpu::Buffer,
    /// Surface vertices (`SurfaceVertex`), unindexed triangles; bind as a vertex buffer.
    pub vertices: wgpu::Buffer,
    /// Indirect dispatch and draw arguments, totals and the window origin (`STATE_*`).
    pub state: wgpu::Buffer,
    /// Per brick of samples ([`MesherUniform::brick_dims`]): [`BRICK_NEAR`] where a particle is
    /// near, so the field is made there (elsewhere it is zero), [`BRICK_WAS_NEAR`] where one
    /// was last frame. Kept from frame to frame.
    pub bricks: wgpu::Buffer,
    /// The per-brick passes' indirect dispatch arguments, then the count of listed bricks
    /// (word [`BRICK_ARGS_LISTED`]).
    pub brick_args: wgpu::Buffer,
    max_groups: u32,
    pipelines: Vec<wgpu::ComputePipeline>,
    groups: Vec<wgpu::BindGroup>,
    brick_scan: PrefixScan,
    triangle_scan: PrefixScan,
    active_scan: PrefixScan,
}

impl GpuMesher {
    /// `particles` is the simulation's particle array (`sim.particles` after a substep), which the
    /// field is splatted from in any order.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue, sim: &GpuSim, particles: &wgpu::Buffer, uniform: MesherUniform) -> Result<Self, MesherError> {
        Self::checked(device, uniform)?;
        Ok(Self::with_kernels(device, queue, &MesherKernels::new(device)?, sim, particles, uniform)?)
    }

    /// Refuses sizes the device cannot hold.
    fn checked(device: &wgpu::Device, uniform: MesherUniform) -> Result<(), MesherTooLarge> {
        let max = max_binding(device);
        if !uniform.fits_u32() {
            let [x, y, z] = uniform.sample_dims().map(|d| d as u64);
            return Err(MesherTooLarge { what: "field", bytes: x * y * z * 4, max });
        }
        let voxels = uniform.num_voxels();
        for (what, bytes) in [
            ("field", uniform.num_samples() as u64 * 4),
            ("voxel arrays", voxels as u64 * 4),
            ("vertex buffer", uniform.max_triangles as u64 * 3 * VERTEX_BYTES),
        ] {
            if bytes > max {
                return Err(MesherTooLarge { what, bytes, max });
            }
        }
        Ok(())
    }

    /// As [`GpuMesher::new`] with pipelines compiled before ([`MesherKernels::new`] on the same
    /// device): new sizes or a new simulation then make buffers and bind groups only.
    pub fn with_kernels(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        kernels: &MesherKernels,
        sim: &GpuSim,
        particles: &wgpu::Buffer,
        uniform: MesherUniform,
    ) -> Result<Self, MesherTooLarge> {
        Self::checked(device, uniform)?;
        let voxels = uniform.num_voxels();
        let none = wgpu::BufferUsages::empty();
        let field = storage(device, "mesher field", uniform.num_samples() as u64 * 4, none);
        let voxel_case = storage(device, "mesher voxel case", voxels as u64 * 4, none);
        let voxel_triangles = storage(device, "mesher voxel triangles", voxels as u64 * 4, none);
        let voxel_active = storage(device, "mesher voxel active", voxels as u64 * 4, none);
        let active = storage(device, "mesher active voxels", voxels as u64 * 4, none);
        let vertices = storage(device, "mesher vertices", uniform.max_triangles.max(1) as u64 * 3 * VERTEX_BYTES, wgpu::BufferUsages::VERTEX);
        let state = storage(device, "mesher state", STATE_WORDS as u64 * 4, wgpu::BufferUsages::INDIRECT);
        let num_bricks = uniform.num_bricks();
        let bricks = storage(device, "mesher brick occupancy", num_bricks as u64 * 4, none);
        // Per brick and one more entry for the totals.
        let brick_slots = storage(device, "mesher brick slots", (num_bricks as u64 + 1) * 4, none);
        let brick_list = storage(device, "mesher brick list", num_bricks as u64 * 4, none);
        let brick_triangles = storage(device, "mesher brick triangles", (num_bricks as u64 + 1) * 4, none);
        let brick_active = storage(device, "mesher brick active voxels", (num_bricks as u64 + 1) * 4, none);
        let brick_args = storage(device, "mesher brick arguments", 16, wgpu::BufferUsages::INDIRECT);
        let tables = case_tables();
        let table: Vec<u32> = tables.offsets.iter().chain(&tables.edges).copied().collect();
        let table = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("mesher case table"),
            contents: cast_slice(&table),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let uniform_buffer = uniform_buffer(device, "mesher uniform", &uniform);
        let pipelines = kernels.pipelines.clone();
        let simu = sim.uniform_buffer();
        let (u, m) = (simu, &uniform_buffer);
        let voxel_entries = [
            (1, m),
            (2, &field),
            (3, &table),
            (4, &voxel_case),
            (5, &voxel_triangles),
            (6, &voxel_active),
            (7, &active),
            (8, &state),
            (10, &bricks),
            (12, &brick_list),
            (13, &brick_triangles),
            (14, &brick_active),
            (15, &brick_args),
        ];
        let pick = |ids: &[u32]| -> Vec<(u32, &wgpu::Buffer)> { voxel_entries.iter().copied().filter(|(b, _)| ids.contains(b)).collect() };
        let groups = vec![
            bind(device, &pipelines[0], &[(2, &state)]),
            bind(device, &pipelines[1], &[(0, u), (2, &state), (3, particles)]),
            bind(device, &pipelines[2], &[(1, m), (2, &state)]),
            bind(device, &pipelines[3], &[(1, m), (4, &bricks)]),
            bind(device, &pipelines[4], &[(0, u), (1, m), (2, &state), (3, particles), (4, &bricks)]),
            bind(device, &pipelines[5], &[(1, m), (4, &bricks), (11, &brick_slots), (13, &brick_triangles), (14, &brick_active)]),
            bind(device, &pipelines[6], &[(1, m), (11, &brick_slots), (12, &brick_list), (15, &brick_args)]),
            bind(device, &pipelines[7], &[(1, m), (6, &field), (7, &bricks), (12, &brick_list), (15, &brick_args)]),
            bind(device, &pipelines[8], &[(0, u), (1, m), (4, &state), (5, particles), (6, &field)]),
            bind(device, &pipelines[9], &[(1, m), (6, &field), (7, &bricks), (12, &brick_list), (15, &brick_args)]),
            bind(device, &pipelines[10], &pick(&[1, 2, 3, 4, 5, 6, 10, 12, 13, 14, 15])),
            bind(device, &pipelines[11], &pick(&[1, 3, 4, 5, 6, 7, 12, 13, 14, 15])),
            bind(device, &pipelines[12], &pick(&[1, 8, 13, 14])),
            bind(
                device,
                &pipelines[13],
                &[(1, m), (2, &field), (3, &table), (4, &voxel_case), (5, &voxel_triangles), (7, &active), (8, &state), (9, &vertices)],
            ),
        ];
        let scan = |data: &wgpu::Buffer| {
            let mut scan = PrefixScan::with_kernels(device, &kernels.scan, data, num_bricks + 1);
            scan.set_len(queue, num_bricks + 1);
            scan
        };
        let (brick_scan, triangle_scan, active_scan) = (scan(&brick_slots), scan(&brick_triangles), scan(&brick_active));
        Ok(Self {
            uniform,
            uniform_buffer,
            field,
            voxel_case,
            voxel_triangles,
            vertices,
            state,
            bricks,
            brick_args,
            max_groups: device.limits().max_compute_workgroups_per_dimension,
            pipelines,
            groups,
            brick_scan,
            triangle_scan,
            active_scan,
        })
    }

    /// Updates the constants that do not change the buffer sizes (iso, window, voxel size).
    pub fn write_uniform(&mut self, queue: &wgpu::Queue, uniform: MesherUniform) {
        debug_assert_eq!((uniform.dims, uniform.max_triangles), (self.uniform.dims, self.uniform.max_triangles));
        self.uniform = uniform;
        queue.write_buffer(&self.uniform_buffer, 0, bytes_of(&uniform));
    }

    /// Records the whole mesher for `num_particles` slots (the simulation's uniform holds it too).
    pub fn encode(&self, pass: &mut wgpu::ComputePass, num_particles: u32) {
        let (p, g, m) = (&self.pipelines, &self.groups, self.max_groups);
        let bricks = self.uniform.num_bricks();
        let per_brick = |pass: &mut wgpu::ComputePass, k: usize| {
            pass.set_pipeline(&p[k]);
            pass.set_bind_group(0, &g[k], &[]);
            pass.dispatch_workgroups_indirect(&self.brick_args, 0);
        };
        dispatch(pass, &p[0], &g[0], 1, m);
        dispatch(pass, &p[1], &g[1], num_particles.div_ceil(WORKGROUP_SIZE), m);
        dispatch(pass, &p[2], &g[2], 1, m);
        dispatch(pass, &p[3], &g[3], bricks.div_ceil(WORKGROUP_SIZE), m);
        dispatch(pass, &p[4], &g[4], num_particles.div_ceil(WORKGROUP_SIZE), m);
        dispatch(pass, &p[5], &g[5], (bricks + 1).div_ceil(WORKGROUP_SIZE), m);
        self.brick_scan.encode(pass, m);
        dispatch(pass, &p[6], &g[6], bricks.div_ceil(WORKGROUP_SIZE), m);
        per_brick(pass, 7);
        dispatch(pass, &p[8], &g[8], num_particles.div_ceil(WORKGROUP_SIZE), m);
        per_brick(pass, 9);
        per_brick(pass, 10);
        self.triangle_scan.encode(pass, m);
        self.active_scan.encode(pass, m);
        per_brick(pass, 11);
        dispatch(pass, &p[12], &g[12], 1, m);
        pass.set_pipeline(&p[13]);
        pass.set_bind_group(0, &g[13], &[]);
        pass.dispatch_workgroups_indirect(&self.state, STATE_DISPATCH * 4);
    }

    /// Byte offset of the indirect draw arguments in [`GpuMesher::state`].
    pub const fn draw_args_offset() -> u64 {
        STATE_DRAW * 4
    }
}
