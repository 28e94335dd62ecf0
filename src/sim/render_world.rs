//! Render-world side of the GPU path: extraction, buffer upkeep, the per-frame compute pass
//! (in the `RenderGraph` schedule, before the cameras draw) and the non-blocking readback. The
//! simulation owns the particles and the grid; stages that read them (the surface, the drawing)
//! own their own state and order themselves after [`AvalancheRenderSystems::Simulate`].

use std::sync::{Arc, Mutex};

use bevy::diagnostic::FrameCount;
use bevy::prelude::*;
use bevy::render::diagnostic::RecordDiagnostics;
use bevy::render::renderer::{RenderContext, RenderDevice, RenderGraph, RenderQueue};
use bevy::render::{Extract, ExtractSchedule, Render, RenderApp, RenderStartup, RenderSystems};
use bytemuck::{pod_collect_to_vec, pod_read_unaligned};

use super::bodies::layout::BodyImpulse;
use super::bodies::scene::BodyScene;
use super::bodies::{FrameBodies, ImpulseChannel, ImpulseReadout};
use super::deposit::{DepositChannel, SnowBaking};
use super::fault::{FaultChannel, GpuFault};
use super::gpu::GpuSim;
use super::gpu::kernels::Kernels;
use super::layout::{COUNTERS_BYTES, Particle, SimUniform, StepCounters, ZoneRemovals};
use super::stats::{ParticleSnapshot, SimBackend, SimReadback, SimStats};
use super::tags::ZoneStats;
use super::{FrameSpawns, SimConfig, build_uniform};
use crate::clock::AvalancheSim;
use crate::compute::readback::StagedReadback;
use crate::compute::{PipelinesCreated, counting_pipelines};
use crate::params::ActiveParams;
use crate::terrain::TerrainPlanes;
use crate::{AvalancheRenderSystems, AvalancheSystems};

/// A GPU readback handed from the render world to the main world.
#[derive(Clone, Debug, Default)]
pub struct GpuReadout {
    pub particles: Vec<Particle>,
    /// Their tags, slot by slot (empty if the simulation keeps none).
    pub tags: Vec<u32>,
    pub counters: StepCounters,
    /// The zones' removals by place, as the counters then held them.
    pub zone_removals: Vec<ZoneRemovals>,
    pub substeps: u64,
}

/// Mailbox for the latest readback (shared by both worlds).
#[derive(Resource, Clone, Default)]
pub struct ReadbackChannel(pub Arc<Mutex<Option<GpuReadout>>>);

/// Mailbox for the latest removal counters (and the zones' by place), read back every frame the
/// staging buffer is free, with the frame ([`FrameSpawns::frame`]) whose substeps they follow
/// (shared by both worlds).
#[derive(Resource, Clone, Default)]
pub struct CounterChannel(pub Arc<Mutex<Option<CounterReadout>>>);

/// The frame, the step counters and the zones' removals by place, of one counter readback.
pub type CounterReadout = (u32, StepCounters, Vec<ZoneRemovals>);

/// What the render world needs from this frame's main world.
#[derive(Resource, Clone)]
struct ExtractedSim {
    config: SimConfig,
    uniform: SimUniform,
    substeps: u32,
    substeps_total: u64,
    spawns: FrameSpawns,
    planes: Option<TerrainPlanes>,
    readback: bool,
    bodies: Arc<BodyScene>,
    frame: u32,
    /// Frames between deposit copies while particles bake ([`SnowBaking::readback_interval`]).
    deposit_interval: u32,
}

/// What a particle readback holds: slots copied, substeps simulated by then, and whether their
/// tags follow the particles.
struct ParticleCopy {
    slots: u32,
    substeps: u64,
}

/// The GPU simulation of the render world. `sim` is `None` until the first frame on the GPU
/// path, or when the configuration does not fit the device (the error is logged once).
#[derive(Resource)]
pub struct GpuSimState {
    /// The simulation's buffers and kernels, once made.
    pub sim: Option<GpuSim>,
    config: Option<SimConfig>,
    /// Counts the simulations made: buffers bound elsewhere belong to one instance.
    instance: u64,
    /// Counts changes of the particles (substeps, releases, resets): what was made from them
    /// at one generation is fresh while it holds.
    generation: u64,
    terrain_generation: u64,
    slots: u32,
    particle_readback: StagedReadback<ParticleCopy>,
    /// The body scene last uploaded.
    bodies: Option<Arc<BodyScene>>,
    /// Body impulse sums; the metadata is the frame of the copy.
    impulse_readback: StagedReadback<u32>,
    /// The removal counters; the metadata is the frame of the copy.
    counter_readback: StagedReadback<u32>,
    /// The deposit; the metadata is the frame ([`FrameSpawns::frame`]) whose bake it follows.
    deposit_readback: StagedReadback<u32>,
    /// The baked count of the latest counters read back, and of the latest deposit copy.
    baked_seen: u32,
    baked_copied: u32,
    /// The frame ([`FrameCount`]) of the latest deposit copy.
    deposit_copied_at: u32,
}

impl GpuSimState {
    /// The canonical particle buffer (`array<Particle>`, `slots()` entries), for rendering.
    pub fn particle_buffer(&self) -> Option<&wgpu::Buffer> {
        self.sim.as_ref().map(|s| &s.particles)
    }
    /// Particle slots in use.
    pub fn slots(&self) -> u32 {
        self.slots
    }
    /// The configuration the simulation was made for.
    pub fn config(&self) -> Option<SimConfig> {
        self.config
    }
    /// Changes whenever the simulation (and so each of its buffers) is made anew.
    pub fn instance(&self) -> u64 {
        self.instance
    }
    /// Changes whenever the particles do (substeps, releases, resets).
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Drops the simulation and every copy in flight (its device was lost): nothing of the old
    /// device is used again, and a new simulation is made if the GPU path resumes.
    pub fn forget(&mut self) {
        if self.sim.is_none() && self.config.is_none() {
            return;
        }
        self.sim = None;
        self.config = None;
        self.bodies = None;
        self.slots = 0;
        self.instance += 1;
        self.generation += 1;
        for readback in [&mut self.impulse_readback, &mut self.counter_readback, &mut self.deposit_readback] {
            readback.clear();
        }
        self.particle_readback.clear();
    }
}

pub(super) fn build(app: &mut App) {
    let channel = ReadbackChannel::default();
    let impulses = ImpulseChannel::default();
    let counters = CounterChannel::default();
    let deposit = app.world().resource::<DepositChannel>().clone();
    let faults = app.world().resource::<FaultChannel>().clone();
    app.insert_resource(channel.clone())
        .insert_resource(impulses.clone())
        .insert_resource(counters.clone())
        .add_systems(PostUpdate, (collect_readback, super::tags::count_zones).chain().in_set(AvalancheSystems::Readback));
    let Some(render_app) = app.get_sub_app_mut(RenderApp) else { return };
    crate::configure_render_sets(render_app);
    render_app
        .insert_resource(channel)
        .insert_resource(impulses)
        .insert_resource(counters)
        .insert_resource(deposit)
        .insert_resource(faults)
        .init_resource::<PipelinesCreated>()
        .insert_resource(GpuSimState {
            sim: None,
            config: None,
            instance: 0,
            generation: 0,
            terrain_generation: 0,
            slots: 0,
            particle_readback: StagedReadback::new("avalanche particle readback"),
            bodies: None,
            impulse_readback: StagedReadback::new("avalanche impulse readback"),
            counter_readback: StagedReadback::new("avalanche counter readback"),
            deposit_readback: StagedReadback::new("avalanche deposit readback"),
            baked_seen: 0,
            baked_copied: 0,
            deposit_copied_at: 0,
        })
        .add_systems(RenderStartup, compile_kernels)
        .add_systems(ExtractSchedule, extract_sim)
        .add_systems(Render, prepare_sim.in_set(AvalancheRenderSystems::PrepareSimulation))
        .add_systems(Render, map_readback.in_set(RenderSystems::Cleanup))
        .add_systems(RenderGraph, run_sim.in_set(AvalancheRenderSystems::Simulate));
}

#[allow(clippy::too_many_arguments)]
fn extract_sim(
    mut commands: Commands,
    stats: Extract<Res<SimStats>>,
    config: Extract<Res<SimConfig>>,
    active: Extract<Res<ActiveParams>>,
    clock: Extract<Res<Time<AvalancheSim>>>,
    spawns: Extract<Res<FrameSpawns>>,
    planes: Extract<Option<Res<TerrainPlanes>>>,
    readback: Extract<Res<SimReadback>>,
    frame: Extract<Res<FrameCount>>,
    bodies: Extract<Res<FrameBodies>>,
    baking: Extract<Option<Res<SnowBaking>>>,
) {
    if stats.backend != SimBackend::Gpu {
        commands.remove_resource::<ExtractedSim>();
        return;
    }
    let mut uniform = planes.as_ref().map(|p| build_uniform(&active, &config.grid(), p, 0)).unwrap_or_default();
    SnowBaking::write_uniform(baking.as_deref(), &mut uniform);
    let deposit_interval = baking.as_ref().map_or(1, |b| b.readback_interval.max(1));
    commands.insert_resource(ExtractedSim {
        config: **config,
        uniform,
        substeps: clock.context().substeps(),
        substeps_total: stats.substeps,
        spawns: spawns.clone(),
        planes: planes.as_ref().map(|p| (**p).clone()),
        readback: readback.enabled && frame.0.is_multiple_of(readback.interval.max(1)),
        bodies: bodies.0.clone(),
        frame: frame.0,
        deposit_interval,
    });
}

/// The simulation's pipelines, compiled once at `RenderStartup` (render world); every
/// [`GpuSim`] the app makes shares them, whatever its capacity or grid.
#[derive(Resource)]
pub struct SimKernels(pub Kernels);

/// Compiles the kernels for this render device (again after Bevy recreates it); a device that
/// refuses them sends the simulation to the CPU path.
fn compile_kernels(
    mut commands: Commands,
    device: Res<RenderDevice>,
    created: Res<PipelinesCreated>,
    faults: Res<FaultChannel>,
    mut state: ResMut<GpuSimState>,
) {
    // Whatever was made on a previous device is not used on this one.
    state.forget();
    let (kernels, n) = counting_pipelines(|| Kernels::new(device.wgpu_device()));
    created.add(n);
    match kernels {
        Ok(kernels) => {
            commands.insert_resource(SimKernels(kernels));
            faults.kernels_compiled(Ok(()));
        }
        Err(err) => {
            commands.remove_resource::<SimKernels>();
            error!("GPU avalanche simulation disabled: {err}");
            faults.kernels_compiled(Err(GpuFault::Kernels(err.to_string())));
        }
    }
}

fn prepare_sim(
    ext: Option<Res<ExtractedSim>>,
    kernels: Option<Res<SimKernels>>,
    mut state: ResMut<GpuSimState>,
    created: Res<PipelinesCreated>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
    faults: Res<FaultChannel>,
) {
    let (Some(ext), Some(kernels)) = (ext, kernels) else { return };
    let device = device.wgpu_device();
    let state = &mut *state;
    if state.config != Some(ext.config) {
        if state.config.is_some() {
            warn!("SimConfig changed: the GPU simulation restarts empty");
        }
        state.config = Some(ext.config);
        state.terrain_generation = 0;
        state.slots = 0;
        state.particle_readback.clear();
        state.impulse_readback.clear();
        state.counter_readback.clear();
        state.deposit_readback.clear();
        (state.baked_seen, state.baked_copied) = (0, 0);
        state.bodies = None;
        state.instance += 1;
        state.generation += 1;
        let (sim, n) = counting_pipelines(|| GpuSim::with_kernels(device, &kernels.0, ext.config.grid(), ext.config.capacity));
        created.add(n);
        // Every slot carries its particle's tag (release zone and time) through the reorders.
        state.sim = match sim {
            Ok(sim) => Some(sim),
            Err(err) => {
                error!("GPU avalanche simulation disabled: {err}. Lower SimConfig::capacity or grid_dims");
                faults.report(GpuFault::DoesNotFit(err.to_string()));
                None
            }
        };
    }
    let Some(sim) = state.sim.as_mut() else { return };
    if let Some(planes) = &ext.planes
        && planes.generation != state.terrain_generation
    {
        match sim.upload_terrain(device, planes) {
            Ok(()) => state.terrain_generation = planes.generation,
            Err(err) => {
                // The main world simulates on this terrain from now on: the CPU path holds it.
                error!("GPU avalanche simulation disabled: the terrain does not fit: {err}");
                faults.report(GpuFault::DoesNotFit(err.to_string()));
                state.sim = None;
                return;
            }
        }
    }
    if state.bodies.as_ref().is_none_or(|b| !Arc::ptr_eq(b, &ext.bodies)) {
        if let Err(err) = sim.upload_bodies(device, &queue, &ext.bodies) {
            error!("rigid bodies not uploaded: {err}; keeping the previous ones");
        }
        state.bodies = Some(ext.bodies.clone());
    }
    if ext.spawns.reset {
        state.slots = 0;
        sim.reset_counters(&queue);
    }
    if let Some(restore) = &ext.spawns.restore {
        // The history is allocated by the law's first uniform, before it is written.
        let n = (restore.particles.len() as u32).min(sim.capacity);
        if let Err(err) = sim.write_uniform(device, &queue, &ext.uniform, n) {
            error!("GPU avalanche simulation disabled: {err}");
            faults.report(GpuFault::DoesNotFit(err.to_string()));
            state.sim = None;
            return;
        }
        sim.write_particles(&queue, 0, &restore.particles[..n as usize]);
        sim.write_tags(&queue, 0, &restore.tags[..restore.tags.len().min(n as usize)]);
        sim.write_history(&queue, &restore.history);
        sim.write_counters(&queue, &restore.counters, &restore.zone_removals);
        sim.write_deposit(&queue, &restore.deposit);
        state.slots = n;
        state.generation += 1;
    }
    let new = &ext.spawns.particles;
    let first = ext.spawns.first_slot.min(sim.capacity);
    let taken = new.len().min((sim.capacity - first) as usize);
    sim.write_particles(&queue, first, &new[..taken]);
    sim.write_tags(&queue, first, &ext.spawns.tags[..ext.spawns.tags.len().min(taken)]);
    let slots = ext.spawns.slots.clamp(first + taken as u32, sim.capacity);
    if taken > 0 || ext.spawns.reset || slots != state.slots {
        state.slots = slots;
        state.generation += 1;
    }
    if let Err(err) = sim.write_uniform(device, &queue, &ext.uniform, state.slots) {
        error!("GPU avalanche simulation disabled: {err}. Lower SimConfig::capacity or use the paper's contact law");
        faults.report(GpuFault::DoesNotFit(err.to_string()));
        state.sim = None;
    }
}

fn run_sim(mut ctx: RenderContext, ext: Option<Res<ExtractedSim>>, mut state: ResMut<GpuSimState>) {
    let Some(ext) = ext else { return };
    let state = &mut *state;
    let Some(sim) = state.sim.as_mut() else { return };
    // GPU time per pass (simulation, mesher; the draws add surface, sprites, glitter) reaches
    // `DiagnosticsStore` as render/avalanche_*/elapsed_gpu when
    // Bevy's `RenderDiagnosticsPlugin` is added and the adapter has timestamp queries.
    let device = ctx.render_device().wgpu_device().clone();
    let diagnostics = ctx.diagnostic_recorder();
    let diagnostics = diagnostics.as_deref();
    let encoder = ctx.command_encoder();
    let span = diagnostics.time_span(encoder, "avalanche_simulation");
    if ext.spawns.clear_deposit {
        sim.clear_deposit(encoder);
    }
    sim.encode_blasts(&device, encoder, &ext.spawns.blasts);
    sim.encode_substeps(encoder, ext.substeps);
    if ext.substeps > 0 {
        sim.encode_bake(encoder, &ext.uniform);
    }
    span.end(encoder);
    if ext.substeps > 0 || !ext.spawns.blasts.is_empty() {
        state.generation += 1;
    }
    let encoder = ctx.command_encoder();
    if ext.readback && state.slots > 0 {
        // Counters, then the particles, then their tags.
        let (particles, tags) = (state.slots as u64 * PARTICLE, state.slots as u64 * TAG);
        let bytes = COUNTERS + particles + tags;
        if let Some(staging) = state.particle_readback.begin(&device, bytes, COUNTERS + sim.capacity as u64 * (PARTICLE + TAG)) {
            encoder.copy_buffer_to_buffer(&sim.counters, 0, staging, 0, COUNTERS);
            encoder.copy_buffer_to_buffer(&sim.particles, 0, staging, COUNTERS, particles);
            encoder.copy_buffer_to_buffer(sim.tags_buffer(), 0, staging, COUNTERS + particles, tags);
            state.particle_readback.copied(bytes, ParticleCopy { slots: state.slots, substeps: ext.substeps_total });
        }
    }
    if let Some(staging) = state.counter_readback.begin(&device, COUNTERS, COUNTERS) {
        encoder.copy_buffer_to_buffer(&sim.counters, 0, staging, 0, COUNTERS);
        state.counter_readback.copied(COUNTERS, ext.spawns.frame);
    }
    let samples = ext.planes.as_ref().map_or(0, |p| p.heights.len() as u64);
    // A copy follows every change of the baked count, also the last one before baking is turned off.
    let due = state.baked_seen != state.baked_copied && ext.frame >= state.deposit_copied_at + ext.deposit_interval;
    if due
        && samples * 4 <= sim.deposit.size()
        && let Some(staging) = state.deposit_readback.begin(&device, samples * 4, samples * 4)
    {
        encoder.copy_buffer_to_buffer(&sim.deposit, 0, staging, 0, samples * 4);
        state.deposit_readback.copied(samples * 4, ext.spawns.frame);
        (state.baked_copied, state.deposit_copied_at) = (state.baked_seen, ext.frame);
    }
    let bytes = sim.bodies.impulse_bytes();
    if bytes > 0
        && let Some(staging) = state.impulse_readback.begin(&device, bytes, bytes)
    {
        sim.bodies.take_impulses(encoder, staging, 0);
        state.impulse_readback.copied(bytes, ext.frame);
    }
}

/// Bytes of the counters (the step's, then the zones') and of one particle in the readback copy
/// (counters first).
const COUNTERS: u64 = COUNTERS_BYTES;
const STEP_COUNTERS: usize = std::mem::size_of::<StepCounters>();
const PARTICLE: u64 = std::mem::size_of::<Particle>() as u64;
const TAG: u64 = std::mem::size_of::<u32>() as u64;

/// After the frame's submit: start mapping fresh copies, or hand mapped ones to the main world.
fn map_readback(
    mut state: ResMut<GpuSimState>,
    device: Res<RenderDevice>,
    channel: Res<ReadbackChannel>,
    impulses: Res<ImpulseChannel>,
    counters: Res<CounterChannel>,
    deposit: Res<DepositChannel>,
) {
    let _ = device.poll(wgpu::PollType::Poll);
    let readout = state.particle_readback.poll(|data, copy| {
        let tags_at = (COUNTERS + copy.slots as u64 * PARTICLE) as usize;
        let tags_end = tags_at + copy.slots as usize * TAG as usize;
        GpuReadout {
            counters: pod_read_unaligned(&data[..STEP_COUNTERS]),
            zone_removals: pod_collect_to_vec(&data[STEP_COUNTERS..COUNTERS as usize]),
            particles: pod_collect_to_vec::<u8, Particle>(&data[COUNTERS as usize..tags_at]),
            tags: pod_collect_to_vec::<u8, u32>(&data[tags_at..tags_end]),
            substeps: copy.substeps,
        }
    });
    if let Some(readout) = readout {
        *channel.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(readout);
    }
    let counted =
        |data: &[u8], frame| (frame, pod_read_unaligned::<StepCounters>(&data[..STEP_COUNTERS]), pod_collect_to_vec(&data[STEP_COUNTERS..COUNTERS as usize]));
    if let Some(readout) = state.counter_readback.poll(counted) {
        state.baked_seen = readout.1.baked;
        *counters.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(readout);
    }
    if let Some(readout) = state.deposit_readback.poll(|data, frame| (frame, pod_collect_to_vec::<u8, u32>(data))) {
        *deposit.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(readout);
    }
    let readout = state.impulse_readback.poll(|data, frame| ImpulseReadout { impulses: pod_collect_to_vec::<u8, BodyImpulse>(data), frame });
    if let Some(readout) = readout {
        impulses.deliver(readout);
    }
}

fn collect_readback(
    channel: Res<ReadbackChannel>,
    counters: Res<CounterChannel>,
    clock: Res<Time<AvalancheSim>>,
    mut slots: ResMut<super::ParticleSlots>,
    (mut stats, mut zones): (ResMut<SimStats>, ResMut<ZoneStats>),
    mut snapshot: ResMut<ParticleSnapshot>,
) {
    if stats.backend == SimBackend::Gpu {
        stats.substeps += clock.context().substeps() as u64;
        stats.sim_time = clock.elapsed_secs();
        stats.slots = slots.in_use;
        if let Some((frame, c, by_zone)) = counters.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take()
            && slots.removed_by(frame, c.gone())
        {
            zones.set_removals(&by_zone);
            stats.removed_outside = c.removed_outside;
            stats.removed_non_finite = c.removed_non_finite;
            stats.baked = c.baked;
            stats.live = slots.live(c.gone()) as u32;
        }
    }
    let Some(readout) = channel.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take() else {
        return;
    };
    stats.measure(&readout.particles, readout.counters);
    *snapshot = ParticleSnapshot {
        particles: readout.particles,
        tags: readout.tags,
        substeps: readout.substeps,
        counters: readout.counters,
        zone_removals: readout.zone_removals,
    };
}
