//! The simulation clock `Time<AvalancheSim>`: pause, single-step, speed, and the number of fixed
//! substeps to run this frame. Δt is never tied to the frame rate.

use bevy::prelude::*;

use crate::params::ActiveParams;

/// How simulated time advances each frame.
#[derive(Reflect, Clone, Copy, Debug, PartialEq)]
pub enum ClockMode {
    /// Follow `Time<Virtual>` scaled by `speed`, in fixed substeps (frame delta capped at 0.1 s).
    RealTime,
    /// Run exactly this many substeps per frame: deterministic, for headless runs and tests.
    FixedSubsteps(u32),
}

/// Context of `Time<AvalancheSim>`.
#[derive(Reflect, Clone, Copy, Debug)]
pub struct AvalancheSim {
    /// Real time or a fixed number of substeps per frame.
    pub mode: ClockMode,
    /// Multiplier on real time in `RealTime` mode; valid 0 ..= 16.
    pub speed: f32,
    /// No substeps while set (a single step still runs one).
    pub paused: bool,
    /// Substeps requested while paused by [`AvalancheSim::single_step`].
    pending_steps: u32,
    /// Simulated time not yet consumed by a whole substep (s).
    accumulator: f32,
    /// Substeps to run this frame, set by [`advance_sim_clock`].
    substeps: u32,
    /// Substep length used this frame (s).
    dt: f32,
    /// Frames whose substeps were capped by `SimSettings::max_substeps_per_frame`.
    pub capped_frames: u64,
}

impl Default for AvalancheSim {
    fn default() -> Self {
        Self { mode: ClockMode::RealTime, speed: 1.0, paused: false, pending_steps: 0, accumulator: 0.0, substeps: 0, dt: 0.0, capped_frames: 0 }
    }
}

impl AvalancheSim {
    /// Runs one substep on the next frame, also while paused.
    pub fn single_step(&mut self) {
        self.pending_steps += 1;
    }
    /// Substeps to run this frame.
    pub fn substeps(&self) -> u32 {
        self.substeps
    }
    /// Substep length this frame (s).
    pub fn dt(&self) -> f32 {
        self.dt
    }
}

/// Advances `Time<AvalancheSim>` and decides this frame's substeps.
pub fn advance_sim_clock(real: Res<Time<Virtual>>, active: Res<ActiveParams>, mut sim: ResMut<Time<AvalancheSim>>) {
    let dt = active.stable_dt();
    let max = active.settings.max_substeps_per_frame;
    let ctx = sim.context_mut();
    ctx.dt = dt;
    let speed = if ctx.speed.is_finite() { ctx.speed.clamp(0.0, 16.0) } else { 1.0 };
    let mut steps = if ctx.paused {
        ctx.accumulator = 0.0;
        0
    } else {
        match ctx.mode {
            ClockMode::FixedSubsteps(n) => n,
            ClockMode::RealTime => {
                ctx.accumulator += real.delta_secs().min(0.1) * speed;
                let n = (ctx.accumulator / dt).floor() as u32;
                ctx.accumulator -= n as f32 * dt;
                n
            }
        }
    };
    steps += std::mem::take(&mut ctx.pending_steps);
    if steps > max {
        ctx.capped_frames += 1;
        ctx.accumulator = 0.0;
        steps = max;
    }
    ctx.substeps = steps;
    sim.advance_by(std::time::Duration::from_secs_f64(steps as f64 * dt as f64));
}
