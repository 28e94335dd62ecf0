//! GPU faults and the fall back to the CPU path: a lost render device, kernels the device refuses
//! (a WGSL error, a limit such as workgroup storage), or a simulation the device cannot hold. The
//! GPU path then stops issuing work, the fault is reported once (a [`GpuFallback`] message, the
//! [`GpuFaulted`] resource and [`SimBackend::CpuAfterFault`]), and the CPU path simulates on from
//! the particles of the last readback. When Bevy recreates a lost device (an app's handler that
//! returns `RenderErrorPolicy::Recover`), the GPU path takes over again from the CPU path's
//! state, contact history and deposit included ([`GpuResumed`]).
//!
//! A lost device reaches the plugin through Bevy's [`RenderErrorHandler`]: at `finish` the
//! plugin wraps the app's handler (insert yours before `App::finish` to have it wrapped), notes
//! the loss, drops the render world's simulation buffers and returns the app's handler's policy.
//! Bevy's default handler quits the app on any render error; one that returns
//! `RenderErrorPolicy::StopRendering` keeps the game running, without drawing, while the CPU
//! path simulates.

use std::sync::{Arc, Mutex, PoisonError};

use bevy::prelude::*;
use bevy::render::error_handler::{ErrorType, RenderError, RenderErrorHandler, RenderErrorPolicy};

use super::cpu::CpuSim;
use super::deposit::SnowDeposit;
use super::layout::{Particle, ParticleHistory, StepCounters, ZoneRemovals};
use super::render_world::GpuSimState;
use super::stats::{ParticleSnapshot, SimBackend, SimStats};
use super::{CpuBackend, ParticleSlots, SimConfig};

/// Why the GPU path stopped.
#[derive(Clone, Debug, PartialEq, Eq, Reflect)]
pub enum GpuFault {
    /// The render device was lost (wgpu's device-lost callback, through Bevy's error handler).
    DeviceLost(String),
    /// The device refused a kernel: its WGSL, or a limit it exceeds (workgroup storage, bindings).
    Kernels(String),
    /// The simulation as configured does not fit the device (buffer or binding limits).
    DoesNotFit(String),
}

impl std::fmt::Display for GpuFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::DeviceLost(why) => write!(f, "the render device was lost ({why})"),
            Self::Kernels(why) => write!(f, "the device refused the simulation's kernels: {why}"),
            Self::DoesNotFit(why) => write!(f, "the simulation does not fit the device: {why}"),
        }
    }
}

/// Mailbox for the first GPU fault, shared by both worlds and the render error handler.
#[derive(Resource, Clone, Default)]
pub struct FaultChannel(Arc<Mutex<FaultMailbox>>);

#[derive(Default)]
struct FaultMailbox {
    /// The fault not yet taken by the main world.
    pending: Option<GpuFault>,
    /// A fault was reported: later ones (Bevy repeats a lost device every frame) are dropped.
    reported: bool,
    /// The render world compiled the kernels for its device (`Some(false)`: the device refused).
    kernels: Option<bool>,
    /// Render devices the kernels compiled on so far, and that count when the fault came.
    devices: u64,
    devices_at_fault: u64,
}

impl FaultChannel {
    /// Reports `fault` unless one was reported before (`false` then).
    pub fn report(&self, fault: GpuFault) -> bool {
        let mut mailbox = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if mailbox.reported {
            return false;
        }
        mailbox.reported = true;
        mailbox.pending = Some(fault);
        mailbox.devices_at_fault = mailbox.devices;
        true
    }

    /// Whether the kernels compiled on a render device made after the fault (Bevy recreated it).
    fn device_recreated(&self) -> bool {
        let mailbox = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        mailbox.kernels == Some(true) && mailbox.devices > mailbox.devices_at_fault
    }

    /// The GPU path resumed: the next fault is reported again.
    fn rearm(&self) {
        let mut mailbox = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        (mailbox.reported, mailbox.pending) = (false, None);
    }

    /// The render world compiled the kernels (`Ok`) or the device refused them.
    pub fn kernels_compiled(&self, result: Result<(), GpuFault>) {
        let ok = result.is_ok();
        if let Err(fault) = result {
            self.report(fault);
        }
        let mut mailbox = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        mailbox.kernels = Some(ok);
        mailbox.devices += ok as u64;
    }

    /// Whether the kernels are compiled for the render device (`None`: not yet tried).
    pub fn kernels(&self) -> Option<bool> {
        self.0.lock().unwrap_or_else(PoisonError::into_inner).kernels
    }

    fn take(&self) -> Option<GpuFault> {
        self.0.lock().unwrap_or_else(PoisonError::into_inner).pending.take()
    }
}

/// Sent once when the GPU path stops and the CPU path takes over.
#[derive(Message, Clone, Debug, PartialEq)]
pub struct GpuFallback {
    /// Why.
    pub fault: GpuFault,
    /// Live particles carried over from the last readback ([`super::stats::SimReadback`]; none
    /// while it was off).
    pub kept: u32,
    /// Particles released since that readback, lost with the GPU state (also not counted in
    /// [`SimStats::released`] any more).
    pub lost: u64,
    /// Substeps the GPU simulated after that readback, undone.
    pub substeps_undone: u64,
}

/// Sent when the GPU path takes over again after a lost device, on the device Bevy made anew.
#[derive(Message, Clone, Debug, PartialEq)]
pub struct GpuResumed {
    /// Live particles carried over from the CPU path, with their contact history.
    pub particles: u32,
}

/// What the GPU path resumes from: the CPU path's state, uploaded before this frame's releases.
#[derive(Clone, Debug, Default)]
pub struct GpuRestore {
    /// The live particles, in the CPU path's order (the first slots).
    pub particles: Vec<Particle>,
    /// Their granular history, in the same order.
    pub history: Vec<ParticleHistory>,
    /// Their tags ([`super::tags::ParticleTag`]), in the same order.
    pub tags: Vec<u32>,
    /// The removal counters.
    pub counters: StepCounters,
    /// The zones' removals by place.
    pub zone_removals: Vec<ZoneRemovals>,
    /// The deposit's counts per height sample (empty: none).
    pub deposit: Vec<u32>,
}

/// A [`GpuRestore`] waiting for this frame's [`super::FrameSpawns`].
#[derive(Resource, Default)]
pub(super) struct PendingRestore(pub Option<Arc<GpuRestore>>);

/// The fault that stopped the GPU path, present until it resumes.
#[derive(Resource, Clone, Debug, PartialEq, Eq, Reflect)]
#[reflect(Resource)]
pub struct GpuFaulted(pub GpuFault);

/// The app's render error handler, which the plugin's wraps.
#[derive(Resource, Clone, Copy)]
struct AppErrorHandler(for<'a> fn(&'a RenderError, &'a mut World, &'a mut World) -> RenderErrorPolicy);

/// Wraps the app's [`RenderErrorHandler`] (at `Plugin::finish`) so a lost device reaches the
/// simulation.
pub fn observe_render_errors(app: &mut App) {
    let Some(handler) = app.world_mut().remove_resource::<RenderErrorHandler>() else { return };
    app.insert_resource(AppErrorHandler(handler.0)).insert_resource(RenderErrorHandler(on_render_error));
}

fn on_render_error(error: &RenderError, main: &mut World, render: &mut World) -> RenderErrorPolicy {
    if error.ty == ErrorType::DeviceLost {
        if let Some(channel) = main.get_resource::<FaultChannel>()
            && channel.report(GpuFault::DeviceLost(error.description.clone()))
        {
            error!("avalanche simulation: the render device was lost; going on on the CPU path");
        }
        if let Some(mut state) = render.get_resource_mut::<GpuSimState>() {
            state.forget();
        }
    }
    match main.get_resource::<AppErrorHandler>() {
        Some(app) => (app.0)(error, main, render),
        None => RenderErrorPolicy::StopRendering,
    }
}

/// Moves the simulation to the CPU path after a GPU fault: from the last readback's particles,
/// counters and the deposit, with the release count rewound to that readback.
pub(super) fn fall_back_to_cpu(
    mut commands: Commands,
    channel: Res<FaultChannel>,
    config: Res<SimConfig>,
    (snapshot, deposit): (Res<ParticleSnapshot>, Res<SnowDeposit>),
    mut slots: ResMut<ParticleSlots>,
    mut stats: ResMut<SimStats>,
    mut sent: MessageWriter<GpuFallback>,
) {
    if stats.backend != SimBackend::Gpu {
        return;
    }
    let Some(fault) = channel.take() else { return };
    let mut cpu = CpuSim::new(config.grid(), config.capacity);
    if snapshot.tags.len() == snapshot.particles.len() {
        cpu.append_tagged(&snapshot.particles, &snapshot.tags);
    } else {
        cpu.append(&snapshot.particles);
    }
    cpu.counters = snapshot.counters;
    cpu.set_zone_removals(&snapshot.zone_removals);
    cpu.trim_removed();
    cpu.deposit = deposit.clone();
    let kept = cpu.particles.iter().filter(|p| p.is_alive()).count() as u32;
    let released = kept as u64 + snapshot.counters.gone();
    let lost = slots.released.saturating_sub(released);
    let substeps_undone = stats.substeps.saturating_sub(snapshot.substeps);
    error!("avalanche simulation on the CPU path from now on: {fault}; {kept} particles kept from the last readback, {lost} released since lost");
    slots.released = released;
    slots.in_use = cpu.particles.len() as u32;
    stats.backend = SimBackend::CpuAfterFault;
    stats.released = released;
    stats.substeps = snapshot.substeps;
    stats.measure(&cpu.particles, cpu.counters);
    commands.insert_resource(CpuBackend(cpu));
    commands.insert_resource(GpuFaulted(fault.clone()));
    sent.write(GpuFallback { fault, kept, lost, substeps_undone });
}

/// Hands the simulation back to the GPU path once the kernels compiled on a device Bevy made
/// after a lost one, from the CPU path's particles, history, counters and deposit.
#[allow(clippy::too_many_arguments)]
pub(super) fn resume_gpu(
    mut commands: Commands,
    channel: Res<FaultChannel>,
    (faulted, config, active): (Option<Res<GpuFaulted>>, Res<SimConfig>, Res<crate::params::ActiveParams>),
    device: Option<Res<bevy::render::renderer::RenderDevice>>,
    (cpu, deposit, planes): (Option<ResMut<CpuBackend>>, Res<SnowDeposit>, Option<Res<crate::terrain::TerrainPlanes>>),
    mut slots: ResMut<ParticleSlots>,
    (mut stats, mut pending): (ResMut<SimStats>, ResMut<PendingRestore>),
    mut sent: MessageWriter<GpuResumed>,
) {
    let (Some(faulted), Some(device), Some(mut cpu)) = (faulted, device, cpu) else { return };
    if stats.backend != SimBackend::CpuAfterFault || !matches!(faulted.0, GpuFault::DeviceLost(_)) || !channel.device_recreated() {
        return;
    }
    let granular = active.dem.model == crate::params::ContactModel::Granular;
    if super::gpu::GpuSim::supports(&device.limits(), &config.grid(), config.capacity, granular).is_err() {
        return;
    }
    cpu.trim_removed();
    let on_terrain = planes.is_some_and(|p| deposit.lies_on(&p));
    let restore = GpuRestore {
        particles: cpu.particles.clone(),
        history: cpu.history.clone(),
        tags: cpu.tags.clone(),
        counters: cpu.counters,
        zone_removals: cpu.zone_removals().to_vec(),
        deposit: if on_terrain { deposit.counts().to_vec() } else { Vec::new() },
    };
    let particles = restore.particles.iter().filter(|p| p.is_alive()).count() as u32;
    info!("avalanche simulation back on the GPU path with {particles} particles");
    slots.resume(restore.particles.len() as u32);
    stats.backend = SimBackend::Gpu;
    pending.0 = Some(Arc::new(restore));
    channel.rearm();
    commands.remove_resource::<CpuBackend>();
    commands.remove_resource::<GpuFaulted>();
    sent.write(GpuResumed { particles });
}
