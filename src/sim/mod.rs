//! The particle simulation: release zones, the GPU pipeline (render world) or the CPU oracle
//! (main world), and statistics.

#[doc(hidden)]
pub mod bake;
#[doc(hidden)]
pub mod bodies;
#[doc(hidden)]
pub mod cpu;
pub mod deposit;
pub mod depth;
pub mod fault;
#[doc(hidden)]
pub mod gpu;
pub mod grid;
pub mod headless;
pub mod layout;
mod render_world;
#[doc(hidden)]
pub mod response;
pub mod slots;
pub mod spawn;
pub mod stats;
pub mod tags;
pub mod trigger;

use std::sync::Arc;

use bevy::prelude::*;
use bevy::render::renderer::{RenderAdapter, RenderDevice};

use crate::AvalancheSystems;
use crate::clock::AvalancheSim;
use crate::params::ActiveParams;
use crate::terrain::TerrainPlanes;
use cpu::CpuSim;
use grid::{CELLS_PER_SLOT, SimGrid};
use layout::{Blast, Particle, SimUniform};
pub use render_world::{GpuSimState, ReadbackChannel};
use spawn::{ReleaseError, ReleaseZone, Released, ZoneState, release_particles_at, zone_placement};
use stats::{ParticleSnapshot, SimBackend, SimReadback, SimStats};
use trigger::{Armed, ReleaseOnEntry, SnowBlast, TriggerError, TriggerRejected, TriggerRelease};

/// Which path to simulate on.
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BackendChoice {
    /// The GPU when the adapter has compute shaders, else the CPU oracle with a warning.
    #[default]
    Auto,
    /// Always the CPU oracle.
    Cpu,
}

/// Structural settings: buffer sizes and the neighbour grid. Read when the simulation starts.
#[derive(Resource, Reflect, Clone, Copy, Debug, PartialEq)]
#[reflect(Resource)]
pub struct SimConfig {
    /// Particle slots (GPU memory: about 96 bytes each with the cell table, plus 256 for the
    /// granular law's contact history); removed particles' slots are taken by later releases.
    pub capacity: u32,
    /// Wrapped grid cells per axis; powers of two ≥ 4. Where they make fewer than four cells a
    /// slot of `capacity`, the grid grows in x and z to that many (see [`SimConfig::grid`]);
    /// fewer slots in use wrap it back down, to these dims and below.
    pub grid_dims: UVec3,
    /// Largest particle radius (m); the grid cell is twice this.
    pub max_radius: f32,
    /// Which path simulates.
    pub backend: BackendChoice,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self { capacity: 1 << 18, grid_dims: UVec3::new(128, 32, 128), max_radius: 0.5, backend: BackendChoice::Auto }
    }
}

impl SimConfig {
    /// The wrapped neighbour-search grid at capacity: `grid_dims` cells of twice `max_radius`,
    /// grown in x and z to about [`CELLS_PER_SLOT`] cells a slot ([`SimGrid::grown_to`]), so a
    /// release wider than the configured grid does not fold onto itself. Its cell table is 4 bytes
    /// a cell. While no more slots are in use than `grid_dims` serve at that many cells each, the
    /// sort wraps to the same grids as without the growth.
    pub fn grid(&self) -> SimGrid {
        SimGrid { dims: self.grid_dims, cell_size: 2.0 * self.max_radius }.grown_to((CELLS_PER_SLOT * self.capacity as u64).next_power_of_two())
    }
}

/// Removes every particle and re-arms every release zone.
#[derive(Message, Clone, Copy, Debug, Default)]
pub struct ResetAvalanche;

/// Sent when a release zone cannot release (also logged).
#[derive(Message, Clone, Debug)]
pub struct ReleaseFailed {
    /// The zone that failed.
    pub zone: Entity,
    /// Why.
    pub error: ReleaseError,
}

/// This frame's new particles and reset, handed to the render world.
#[derive(Resource, Clone, Debug, Default)]
pub struct FrameSpawns {
    /// The frame ([`ParticleSlots::frame`]); tags the removal counters read back after it.
    pub frame: u32,
    /// Every particle is removed first.
    pub reset: bool,
    /// Slot of `particles[0]`: at or past every live particle (see [`ParticleSlots`]).
    pub first_slot: u32,
    /// Slots the substeps cover after the releases.
    pub slots: u32,
    /// The new particles.
    pub particles: Arc<Vec<Particle>>,
    /// Their tags ([`tags::ParticleTag`]), one per new particle.
    pub tags: Arc<Vec<u32>>,
    /// This frame's valid blasts, applied after the new particles are placed.
    pub blasts: Arc<Vec<Blast>>,
    /// The deposit is emptied first ([`deposit::ClearDeposit`] or a reset).
    pub clear_deposit: bool,
    /// The GPU path resumes from this state in the first slots before the new particles.
    pub restore: Option<Arc<fault::GpuRestore>>,
}

pub use slots::ParticleSlots;

/// The CPU path's state, present only when it simulates.
#[derive(Resource, Deref, DerefMut)]
pub struct CpuBackend(pub CpuSim);

/// The uniform both paths read: validated coefficients, grid and terrain.
pub fn build_uniform(active: &ActiveParams, grid: &SimGrid, planes: &TerrainPlanes, slots: u32) -> SimUniform {
    let mut u = SimUniform::default();
    active.write_uniform(&mut u);
    u.grid_dims = grid.dims.to_array();
    u.num_cells = grid.num_cells();
    u.cell_size = grid.cell_size;
    u.terrain_origin = planes.origin.to_array();
    u.terrain_cell = planes.cell_size;
    u.terrain_dims = planes.cells.to_array();
    u.num_particles = slots;
    u
}

/// Simulates particles on the GPU (or the CPU fallback) and keeps [`SimStats`].
pub struct ParticleSimPlugin;

impl Plugin for ParticleSimPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<SimConfig>()
            .init_resource::<SimStats>()
            .init_resource::<SimReadback>()
            .init_resource::<ParticleSnapshot>()
            .init_resource::<FrameSpawns>()
            .init_resource::<ParticleSlots>()
            .init_resource::<bodies::FrameBodies>()
            .init_resource::<tags::ZoneStats>()
            .register_type::<tags::ZoneStats>()
            .register_type::<tags::ZoneNumber>()
            .register_type::<depth::SnowBurial>()
            .add_message::<ResetAvalanche>()
            .add_message::<ReleaseFailed>()
            .add_message::<TriggerRelease>()
            .add_message::<SnowBlast>()
            .add_message::<TriggerRejected>()
            .add_message::<deposit::ClearDeposit>()
            .init_resource::<deposit::SnowDeposit>()
            .init_resource::<deposit::DepositChannel>()
            .init_resource::<fault::FaultChannel>()
            .add_message::<fault::GpuFallback>()
            .add_message::<fault::GpuResumed>()
            .init_resource::<fault::PendingRestore>()
            .register_type::<fault::GpuFaulted>()
            .register_type::<deposit::SnowBaking>()
            .register_type::<SimConfig>()
            .register_type::<SimStats>()
            .register_type::<SimReadback>()
            .register_type::<ReleaseZone>()
            .register_type::<Armed>()
            .register_type::<ReleaseOnEntry>()
            .add_systems(
                PostUpdate,
                (
                    (choose_backend, fault::fall_back_to_cpu, fault::resume_gpu, trigger::entry_triggers, release_zones)
                        .chain()
                        .in_set(AvalancheSystems::Spawn),
                    (step_cpu, deposit::collect_deposit).chain().in_set(AvalancheSystems::Step),
                ),
            );
        if app.is_plugin_added::<bevy::render::RenderPlugin>() {
            load_particle_library(app);
        }
        render_world::build(app);
        app.add_systems(PostUpdate, depth::update_snow_depth.in_set(AvalancheSystems::Queries)).add_systems(
            PostUpdate,
            (deposit::check_baking.in_set(AvalancheSystems::Spawn).before(release_zones), deposit::redraw_deposit.in_set(AvalancheSystems::Readback)),
        );
    }

    fn finish(&self, app: &mut App) {
        fault::observe_render_errors(app);
    }
}

/// The particle layout as a shader library: `#import bevy_avalanche::particle::Particle` in a
/// material that binds `GpuSimState::particle_buffer()` (the snow draws import it too). Loading
/// it again changes nothing.
pub(crate) fn load_particle_library(app: &mut App) {
    bevy::shader::load_shader_library!(app, "particle.wgsl");
}

/// Decides the path on the first frame that can: the GPU's waits for the render world to have
/// compiled the kernels (a device that refuses them sends it to the CPU path at once).
fn choose_backend(
    mut commands: Commands,
    config: Res<SimConfig>,
    faults: Res<fault::FaultChannel>,
    active: Res<ActiveParams>,
    mut stats: ResMut<SimStats>,
    device: Option<Res<RenderDevice>>,
    adapter: Option<Res<RenderAdapter>>,
) {
    if stats.backend != SimBackend::Pending {
        return;
    }
    let compute = device.as_ref().is_some_and(|d| d.limits().max_compute_workgroups_per_dimension > 0)
        && adapter.is_none_or(|a| a.get_downlevel_capabilities().flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS));
    stats.backend = match config.backend {
        BackendChoice::Cpu => SimBackend::Cpu,
        BackendChoice::Auto if compute && faults.kernels().is_none() => return,
        BackendChoice::Auto if compute => {
            // A configuration the device cannot hold goes to the CPU path before any release.
            let granular = active.dem.model == crate::params::ContactModel::Granular;
            if let Some(device) = &device
                && let Err(err) = gpu::GpuSim::supports(&device.limits(), &config.grid(), config.capacity, granular)
            {
                faults.report(fault::GpuFault::DoesNotFit(err.to_string()));
            }
            SimBackend::Gpu
        }
        BackendChoice::Auto => {
            warn!("no GPU compute shaders available: simulating avalanches on the CPU");
            SimBackend::Cpu
        }
    };
    if stats.backend == SimBackend::Cpu {
        commands.insert_resource(CpuBackend(CpuSim::new(config.grid(), config.capacity)));
    }
    info!("avalanche simulation backend: {:?}", stats.backend);
}

#[allow(clippy::too_many_arguments)]
fn release_zones(
    mut commands: Commands,
    (mut resets, mut clears, mut deposit): (MessageReader<ResetAvalanche>, MessageReader<deposit::ClearDeposit>, ResMut<deposit::SnowDeposit>),
    mut failed: MessageWriter<ReleaseFailed>,
    (mut triggers, mut blasts, mut rejected): (MessageReader<TriggerRelease>, MessageReader<SnowBlast>, MessageWriter<TriggerRejected>),
    zones: Query<ZoneState>,
    planes: Option<Res<TerrainPlanes>>,
    config: Res<SimConfig>,
    mut slots: ResMut<ParticleSlots>,
    mut spawns: ResMut<FrameSpawns>,
    mut active: ResMut<ActiveParams>,
    (mut stats, mut pending): (ResMut<SimStats>, ResMut<fault::PendingRestore>),
    (mut zone_stats, numbers): (ResMut<tags::ZoneStats>, Query<&tags::ZoneNumber>),
    mut cpu: Option<ResMut<CpuBackend>>,
) {
    if stats.backend == SimBackend::Pending {
        // Releases, triggers and blasts wait for the path to be decided.
        return;
    }
    slots.next_frame();
    let reset = resets.read().count() > 0;
    let clear_deposit = clears.read().count() > 0 || reset;
    if clear_deposit {
        deposit.clear();
        if let Some(cpu) = cpu.as_mut() {
            cpu.deposit.clear();
        }
    }
    if reset {
        slots.reset();
        if let Some(cpu) = cpu.as_mut() {
            cpu.clear();
        }
        let backend = stats.backend;
        *stats = SimStats { backend, ..default() };
        zone_stats.reset();
    }
    // Releases overwrite removed particles: from the live count of the last sort on (exact on the
    // CPU, where the removed ones sorted last are dropped first; bounded on the GPU).
    let first = match cpu.as_mut() {
        Some(cpu) => {
            cpu.trim_removed();
            cpu.particles.len() as u32
        }
        None => slots.first_free_on_gpu(),
    };
    slots.in_use = first;
    // A GPU path resuming from the CPU path's state (after a lost device) uploads it first.
    let restore = pending.0.take().filter(|_| !reset);
    *spawns = FrameSpawns { frame: slots.frame, reset, first_slot: first, slots: first, clear_deposit, restore, ..default() };
    let mut reject = |error: TriggerError| {
        warn!("trigger ignored: {error}");
        rejected.write(TriggerRejected { error });
    };
    let mut called = Vec::new();
    for t in triggers.read() {
        if zones.contains(t.zone) { called.push(t.zone) } else { reject(TriggerError::NotAZone(t.zone)) }
    }
    let mut frame_blasts = Vec::new();
    let mut blasted = Vec::new();
    for blast in blasts.read() {
        match blast.validate() {
            Ok(b) => {
                frame_blasts.push(b);
                for (entity, zone, _, armed, transform) in &zones {
                    let centre = zone_placement(transform).inverse_transform_point(blast.center.xz());
                    if armed && zone.shape.distance(centre) <= blast.radius {
                        blasted.push(entity);
                    }
                }
            }
            Err(error) => reject(error),
        }
    }
    let Some(planes) = planes else { return };
    let mut batch = Vec::new();
    let mut batch_tags = Vec::new();
    let second = tags::ParticleTag::second(stats.sim_time);
    for (entity, zone, released, armed, transform) in &zones {
        let spent = released && !reset;
        let release = called.contains(&entity) || if armed { !spent && blasted.contains(&entity) } else { !spent };
        if !release {
            continue;
        }
        let room = config.capacity.saturating_sub(first + batch.len() as u32) as u64;
        match release_particles_at(zone, zone_placement(transform), &planes, config.max_radius, room) {
            Ok(particles) => {
                commands.entity(entity).insert(Released { particles: particles.len() as u32 });
                let mass = particles.iter().map(Particle::mass).fold(f32::INFINITY, f32::min);
                if mass < active.min_mass {
                    active.min_mass = mass;
                }
                let number = numbers.get(entity).map_or_else(
                    |_| {
                        let n = zone_stats.number(entity);
                        commands.entity(entity).insert(tags::ZoneNumber(n));
                        n
                    },
                    |n| n.0,
                );
                zone_stats.add_released(number, particles.len() as u64);
                let tag = tags::ParticleTag { zone: number, released_s: second }.pack();
                batch_tags.extend(std::iter::repeat_n(tag, particles.len()));
                batch.extend(particles);
            }
            Err(error) => {
                warn!("release zone {entity} did not release: {error}");
                commands.entity(entity).insert(Released { particles: 0 });
                stats.rejected_releases += 1;
                failed.write(ReleaseFailed { zone: entity, error });
            }
        }
    }
    if let Some(cpu) = cpu.as_mut() {
        cpu.append_tagged(&batch, &batch_tags);
        cpu.apply_blasts(&frame_blasts);
    }
    slots.released += batch.len() as u64;
    slots.in_use = first + batch.len() as u32;
    stats.released = slots.released;
    spawns.slots = slots.in_use;
    spawns.particles = Arc::new(batch);
    spawns.tags = Arc::new(batch_tags);
    spawns.blasts = Arc::new(frame_blasts);
}

#[allow(clippy::too_many_arguments)]
fn step_cpu(
    cpu: Option<ResMut<CpuBackend>>,
    bodies: Res<bodies::FrameBodies>,
    planes: Option<Res<TerrainPlanes>>,
    (active, baking): (Res<ActiveParams>, Option<Res<deposit::SnowBaking>>),
    clock: Res<Time<AvalancheSim>>,
    readback: Res<SimReadback>,
    mut stats: ResMut<SimStats>,
    mut snapshot: ResMut<ParticleSnapshot>,
) {
    let (Some(mut cpu), Some(planes)) = (cpu, planes) else { return };
    if !Arc::ptr_eq(&cpu.bodies, &bodies.0) {
        cpu.bodies = bodies.0.clone();
    }
    let mut u = build_uniform(&active, &cpu.grid, &planes, cpu.particles.len() as u32);
    deposit::SnowBaking::write_uniform(baking.as_deref(), &mut u);
    let steps = clock.context().substeps();
    if !cpu.particles.is_empty() && steps > 0 {
        for _ in 0..steps {
            cpu.step(&u, &planes);
        }
        cpu.bake(&u, &planes);
        stats.substeps += steps as u64;
    }
    stats.sim_time = clock.elapsed_secs();
    stats.measure(&cpu.particles, cpu.counters);
    if readback.enabled {
        snapshot.particles.clone_from(&cpu.particles);
        snapshot.tags.clone_from(&cpu.tags);
        snapshot.substeps = stats.substeps;
        snapshot.counters = cpu.counters;
        snapshot.zone_removals.clear();
        snapshot.zone_removals.extend_from_slice(cpu.zone_removals());
    }
}
