//! Runs a loaded scenario on the GPU pipeline or the CPU oracle and measures it.

use std::io::IsTerminal;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use bevy::math::{Vec2, Vec3};
use serde::Serialize;

use super::file::ScenarioError;
use super::load::LoadedScenario;
use bevy_avalanche::sim::build_uniform;
use bevy_avalanche::sim::cpu::{build_depth, flow_depth};
use bevy_avalanche::sim::grid::SimGrid;
use bevy_avalanche::sim::headless::{HeadlessError, HeadlessSim};
use bevy_avalanche::sim::layout::{Particle, StepCounters};

/// Which path simulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Backend {
    Gpu,
    Cpu,
}

/// How progress is reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// A progress bar on a terminal, plain log lines otherwise.
    Auto,
    Quiet,
}

pub struct RunOptions {
    pub backend: Backend,
    pub progress: Progress,
    /// Set (by Ctrl-C, say) to stop early; what was simulated is still measured and written.
    pub stop: Arc<AtomicBool>,
}

/// One row of the time series.
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    pub t: f32,
    pub kinetic_energy_j: f64,
    pub centroid: [f32; 3],
    pub mean_speed: f32,
    pub max_speed: f32,
}

/// How far the snow ran, along the fall line from the highest release point.
#[derive(Debug, Clone, Serialize)]
pub struct Runout {
    /// Horizontal unit direction of steepest descent at the highest release point (x, z).
    pub fall_line: [f32; 2],
    pub release_top: [f32; 3],
    /// The deposited particle farthest along the fall line.
    pub farthest: [f32; 3],
    /// Its distance along the fall line (m).
    pub distance_m: f32,
    /// Its horizontal distance from the release top (m).
    pub horizontal_m: f32,
    /// Height of the release top above the terrain under it (m).
    pub drop_m: f32,
    /// α = atan(drop / horizontal), degrees.
    pub travel_angle_deg: f32,
}

/// Everything `summary.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub backend: Backend,
    pub particles_released: u32,
    pub removed_outside: u32,
    pub removed_non_finite: u32,
    pub in_domain: u32,
    /// Heights in this summary are above this elevation (the terrain's lowest, m): the run works
    /// relative to it so that f32 precision does not depend on where the mountain is.
    pub elevation_origin_m: f64,
    /// Live particles in the deposit: every one after a stop by the energy rule (the avalanche has
    /// stopped, as operational models count it), else those slower than `settle_speed`.
    pub deposited: u32,
    pub moving: u32,
    pub settle_speed: f32,
    pub mass_released_kg: f64,
    pub mass_deposited_kg: f64,
    pub mass_moving_kg: f64,
    /// Mass still faster than `settle_speed` at the end, whether counted in the deposit or not.
    pub mass_still_moving_kg: f64,
    pub mass_removed_kg: f64,
    pub simulated_time_s: f32,
    /// When the stop rule (kinetic energy below `stop_energy` × its peak) ended the run, if it did.
    pub stop_time_s: Option<f32>,
    /// The stop rule's fraction of the peak kinetic energy (0: none).
    pub stop_energy: f32,
    /// The largest kinetic energy of the run (J) and when it was reached (s).
    pub peak_kinetic_energy_j: f64,
    pub peak_time_s: f32,
    pub stop_reason: String,
    pub max_speed_m_s: f32,
    /// The largest slope-normal flow thickness (m) of the run.
    pub max_flow_thickness_m: f32,
    pub runout: Option<Runout>,
    pub time_series: Vec<Sample>,
}

/// A finished run: its summary and grids on the heightmap's samples (row-major, z rows).
pub struct RunResult {
    pub summary: Summary,
    /// Deposited snow depth (m): each settled particle's volume (its mass over the released
    /// density) over the cell area.
    pub deposit: Vec<f32>,
    /// Highest speed seen over each sample (m/s).
    pub peak_speed: Vec<f32>,
    /// Highest slope-normal flow thickness seen over each sample (m), from the flow depth field
    /// at the particles (every 0.05 s).
    pub peak_thickness: Vec<f32>,
    pub particles: Vec<Particle>,
    /// (simulated time, substep, particles) every `snapshots_every` substeps, when asked for.
    pub snapshots: Vec<(f32, u64, Vec<Particle>)>,
}

/// The neighbour grid of a scenario: cells of one particle diameter over the terrain, with a
/// table sized from the particle count (see [`SimGrid::for_particles`]).
pub fn grid_for(l: &LoadedScenario) -> SimGrid {
    let (lo, hi) = l.planes.height_range;
    let size = l.planes.size();
    SimGrid::for_particles(Vec3::new(size.x, hi - lo + 16.0, size.y), 2.0 * l.scenario.particle_radius, l.particles.len() as u64)
}

/// The sample of the heightmap nearest (x, z).
fn nearest_sample(l: &LoadedScenario, p: Vec3) -> Option<usize> {
    let f = ((Vec2::new(p.x, p.z) - l.map.origin) / l.map.cell_size).round();
    (f.x >= 0.0 && f.y >= 0.0 && (f.x as u32) < l.map.width && (f.y as u32) < l.map.depth).then(|| (f.y as u32 * l.map.width + f.x as u32) as usize)
}

pub fn run(l: &LoadedScenario, opts: &RunOptions) -> Result<RunResult, ScenarioError> {
    let n = l.particles.len() as u32;
    let grid = grid_for(l);
    let u = build_uniform(&l.params, &grid, &l.planes, n);
    let mut stepper = match opts.backend {
        Backend::Cpu => HeadlessSim::cpu(grid, n, &l.planes, u),
        Backend::Gpu => HeadlessSim::gpu(grid, n, &l.planes, u).map_err(|e| match e {
            HeadlessError::Device(e) => ScenarioError::new(&l.file, format!("GPU path: {e} (use --cpu)")),
            e => ScenarioError::new(&l.file, format!("GPU path: {e}")),
        })?,
    };
    stepper.add(&l.particles);

    let s = &l.scenario;
    let dt = u.dt;
    let mut chunk = ((0.05 / dt).round() as u32).max(1);
    let snapshot_every = s.outputs.snapshots_every.filter(|&k| k > 0);
    if let Some(k) = snapshot_every {
        // A chunk that divides K, so snapshots fall on chunk boundaries.
        chunk = (1..=chunk.min(k)).rev().find(|c| k % c == 0).unwrap_or(1);
    }
    let mut snapshots = Vec::new();
    let settle_speed = s.stop_speed.unwrap_or(0.1);
    let bar = (opts.progress == Progress::Auto && std::io::stderr().is_terminal()).then(|| {
        let bar = indicatif::ProgressBar::new((s.duration * 1000.0) as u64);
        bar.set_style(indicatif::ProgressStyle::with_template("{wide_bar} {msg}").unwrap());
        bar
    });
    let started = Instant::now();
    let mut peak_speed = vec![0.0f32; l.map.heights.len()];
    let mut peak_thickness = vec![0.0f32; l.map.heights.len()];
    let mut field = Vec::new();
    let mut series = Vec::new();
    let (mut t, mut steps, mut stop_time, mut reason) = (0.0f32, 0u64, None, "duration reached".to_string());
    let mut next_line = 0.1;
    let (mut peak_energy, mut peak_time) = (0.0f64, 0.0f32);
    let (mut particles, mut counters) = (stepper.particles(), stepper.counters());
    loop {
        if snapshot_every.is_some_and(|k| steps % k as u64 == 0) {
            snapshots.push((t, steps, particles.clone()));
        }
        let sample = measure(&particles, t);
        build_depth(&u, &particles, &mut field);
        for p in particles.iter().filter(|p| p.is_alive()) {
            if let Some(i) = nearest_sample(l, p.position()) {
                peak_speed[i] = peak_speed[i].max(p.velocity().length());
                let n_y = l.planes.plane_at(p.position().x, p.position().z).map_or(1.0, |n| n.y);
                peak_thickness[i] = peak_thickness[i].max(flow_depth(&u, &field, p.position(), n_y));
            }
        }
        let energy = sample.kinetic_energy_j;
        if energy > peak_energy {
            (peak_energy, peak_time) = (energy, t);
        }
        series.push(sample);
        if opts.stop.load(Ordering::Relaxed) {
            reason = "interrupted".into();
            break;
        }
        // After the release started moving: the energy has peaked and fallen since.
        if s.stop_energy > 0.0 && peak_energy > 0.0 && energy < s.stop_energy as f64 * peak_energy {
            stop_time = Some(t);
            reason = format!("kinetic energy below {} % of its peak", s.stop_energy * 100.0);
            break;
        }
        if t >= s.duration {
            break;
        }
        let k = chunk.min(((s.duration - t) / dt).ceil().max(1.0) as u32);
        stepper.step(k);
        (particles, counters) = (stepper.particles(), stepper.counters());
        steps += k as u64;
        t += k as f32 * dt;
        let rate = steps as f64 / started.elapsed().as_secs_f64().max(1e-9);
        let eta = (s.duration - t).max(0.0) as f64 / dt as f64 / rate;
        let msg = format!("t = {t:6.2} / {:.2} s  {rate:7.0} steps/s  ETA {eta:4.0} s", s.duration);
        match &bar {
            Some(bar) => {
                bar.set_position((t * 1000.0) as u64);
                bar.set_message(msg);
            }
            None if opts.progress == Progress::Auto && t >= next_line * s.duration => {
                eprintln!("{msg}");
                next_line += 0.1;
            }
            None => {}
        }
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }

    let cell_area = l.map.cell_size * l.map.cell_size;
    let mut deposit = vec![0.0f32; l.map.heights.len()];
    let (mut deposited, mut moving, mut mass_dep, mut mass_mov, mut mass_removed) = (0u32, 0u32, 0.0f64, 0.0f64, 0.0f64);
    let mut still_moving = 0.0f64;
    let deposit_speed = if stop_time.is_some() { f32::INFINITY } else { settle_speed };
    for p in &particles {
        if p.is_alive() && p.velocity().length() >= settle_speed {
            still_moving += p.mass() as f64;
        }
        if !p.is_alive() {
            mass_removed += p.mass() as f64;
        } else if p.velocity().length() < deposit_speed {
            deposited += 1;
            mass_dep += p.mass() as f64;
            if let Some(i) = nearest_sample(l, p.position()) {
                deposit[i] += p.mass() / l.deposit_density / cell_area;
            }
        } else {
            moving += 1;
            mass_mov += p.mass() as f64;
        }
    }
    let summary = Summary {
        scenario: l.file.display().to_string(),
        backend: opts.backend,
        particles_released: n,
        removed_outside: counters.removed_outside,
        removed_non_finite: counters.removed_non_finite,
        elevation_origin_m: l.elevation_origin,
        in_domain: deposited + moving,
        deposited,
        moving,
        settle_speed,
        mass_released_kg: l.particles.iter().map(|p| p.mass() as f64).sum(),
        mass_deposited_kg: mass_dep,
        mass_moving_kg: mass_mov,
        mass_still_moving_kg: still_moving,
        mass_removed_kg: mass_removed,
        simulated_time_s: t,
        stop_time_s: stop_time,
        stop_energy: s.stop_energy,
        peak_kinetic_energy_j: peak_energy,
        peak_time_s: peak_time,
        stop_reason: reason,
        max_speed_m_s: series.iter().map(|s| s.max_speed).fold(0.0, f32::max),
        max_flow_thickness_m: peak_thickness.iter().copied().fold(0.0, f32::max),
        runout: runout(l, &particles, deposit_speed),
        time_series: series,
    };
    Ok(RunResult { summary, deposit, peak_speed, peak_thickness, particles, snapshots })
}

fn measure(particles: &[Particle], t: f32) -> Sample {
    let mut stats = bevy_avalanche::sim::stats::SimStats::default();
    stats.measure(particles, StepCounters::default());
    Sample { t, kinetic_energy_j: stats.kinetic_energy as f64, centroid: stats.centroid.to_array(), mean_speed: stats.mean_speed, max_speed: stats.max_speed }
}

fn runout(l: &LoadedScenario, particles: &[Particle], settle_speed: f32) -> Option<Runout> {
    let top = l.release_top;
    let n = l.planes.plane_at(top.x, top.z)?;
    let mut dir = Vec2::new(n.x, n.z);
    if dir.length() < 1e-4 {
        dir = Vec2::X;
    }
    let dir = dir.normalize();
    let far = particles
        .iter()
        .filter(|p| p.is_alive() && p.velocity().length() < settle_speed)
        .map(|p| p.position())
        .max_by(|a, b| (Vec2::new(a.x, a.z) - Vec2::new(top.x, top.z)).dot(dir).total_cmp(&(Vec2::new(b.x, b.z) - Vec2::new(top.x, top.z)).dot(dir)))?;
    let d = Vec2::new(far.x - top.x, far.z - top.z);
    let ground = l.planes.height_at(far.x, far.z)?;
    let (horizontal, drop) = (d.length(), top.y - ground);
    Some(Runout {
        fall_line: dir.to_array(),
        release_top: top.to_array(),
        farthest: far.to_array(),
        distance_m: d.dot(dir),
        horizontal_m: horizontal,
        drop_m: drop,
        travel_angle_deg: drop.atan2(horizontal).to_degrees(),
    })
}
