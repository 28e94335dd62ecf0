//! GPU faults and the fall back to the CPU path: a lost render device, kernels the device refuses
//! (a WGSL error, a limit such as workgroup storage), or a simulation the device cannot hold. The
//! GPU path then stops issuing work, the fault is reported once (a [`GpuFallback`] message, the
//! [`GpuFaulted`] resource and [`SimBackend::CpuAfterFault`]), and the CPU path simulates on from
//! the particles of the last readback.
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
        true
    }

    /// The render world compiled the kernels (`Ok`) or the device refused them.
    pub fn kernels_compiled(&self, result: Result<(), GpuFault>) {
        let ok = result.is_ok();
        if let Err(fault) = result {
            self.report(fault);
        }
        self.0.lock().unwrap_or_else(PoisonError::into_inner).kernels = Some(ok);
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

/// The fault that stopped the GPU path, present from then on.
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
    cpu.append(&snapshot.particles);
    cpu.counters = snapshot.counters;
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
