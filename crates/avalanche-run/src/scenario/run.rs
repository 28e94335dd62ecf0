//! Runs a loaded scenario on the GPU pipeline or the CPU oracle and measures it.

use std::io::IsTerminal;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use bevy::math::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

use super::checkpoint::{self, Checkpoints, Fingerprint, SavedParticles};
use super::file::RunoutMeasure;
use super::file::ScenarioError;
use super::load::LoadedScenario;
use super::rasters::{RasterGrid, TravelAngles, pressure_kpa, raise};
use super::thalweg::{Thalweg, ThalwegRunout};
use bevy_avalanche::compute::headless_device;
use bevy_avalanche::params::{DemParams, TerrainContact};
use bevy_avalanche::sim::build_uniform;
use bevy_avalanche::sim::grid::SimGrid;
use bevy_avalanche::sim::headless::{HeadlessError, HeadlessSim, SimState};
use bevy_avalanche::sim::layout::{Particle, StepCounters};

/// Which path simulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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
    /// Set (by Ctrl-C, say) to stop early; what was simulated is still measured and written
    /// (and checkpointed, when checkpoints are on).
    pub stop: Arc<AtomicBool>,
    /// Where checkpoints go and whether to resume from one (None: no checkpoints).
    pub checkpoints: Option<Checkpoints>,
}

/// The stop reason of a run stopped by [`RunOptions::stop`].
pub const INTERRUPTED: &str = "interrupted";

/// One row of the time series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub t: f32,
    pub kinetic_energy_j: f64,
    pub centroid: [f32; 3],
    pub mean_speed: f32,
    pub max_speed: f32,
}

/// How far the snow ran, along the fall line from the highest release point (without a path).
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

/// The coefficients and steps a run used, after defaults and validation.
#[derive(Debug, Clone, Serialize)]
pub struct Resolved {
    pub dem: DemParams,
    pub terrain: TerrainContact,
    pub particle_radius_m: f32,
    /// The substep (s), after the contact time's bound.
    pub dt_s: f32,
    pub substeps: u64,
    /// How often the peak rasters were taken (s).
    pub peak_interval_s: f32,
    /// The density (kg/m³) the thickness rasters count the snow at, and pressure uses.
    pub snow_density: f32,
}

/// Everything `summary.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    /// `avalanche-run`'s version.
    pub version: String,
    pub backend: Backend,
    /// The GPU adapter (name and driver), or `cpu`.
    pub adapter: String,
    /// Wall time of the simulation (s); not part of what a repeated run reproduces.
    pub wall_time_s: f64,
    pub parameters: Resolved,
    /// Inputs the run ignored and other notes.
    pub warnings: Vec<String>,
    /// Its place in a batch, if it ran in one.
    pub job: Option<super::batch::JobInfo>,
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
    /// The largest peak pressure (kPa).
    pub max_pressure_kpa: f32,
    /// The runout along the fall line from the highest release point to the farthest deposited
    /// particle.
    pub fall_line_runout: Option<Runout>,
    /// The runout along the scenario's path (AIMEC's measure), when it gives one.
    pub thalweg_runout: Option<ThalwegRunout>,
    pub time_series: Vec<Sample>,
}

/// A finished run: its summary and rasters on the heightmap's samples (row-major, z rows; see
/// `rasters.rs` for how particles are binned).
pub struct RunResult {
    pub summary: Summary,
    /// Deposit thickness, slope-normal (m): the settled particles at the end.
    pub deposit: Vec<f32>,
    /// Highest depth-averaged speed seen over each cell (m/s), every `peak_interval_s`.
    pub peak_speed: Vec<f32>,
    /// Highest slope-normal flow thickness seen over each cell (m), every `peak_interval_s`.
    pub peak_thickness: Vec<f32>,
    /// Highest pressure ρ·v² over each cell (kPa), from the peak speed.
    pub peak_pressure: Vec<f32>,
    /// Highest travel angle over each cell (degrees): the mass-weighted mean over the cell of
    /// γ = atan((z₀ − z) / s), z₀ a particle's release height and s the horizontal length of its
    /// path (sampled every peak interval), as AvaFrame's `pta`.
    pub peak_travel_angle: Vec<f32>,
    /// The runout along the path, with its profile.
    pub thalweg: Option<ThalwegRunout>,
    /// At each of the scenario's `time_steps`: the time sampled (s), flow thickness (m) and
    /// speed (m/s) rasters.
    pub time_steps: Vec<(f32, Vec<f32>, Vec<f32>)>,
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

/// The run loop's measurements so far: with the simulation's state, all that the rest of a run
/// depends on (what a checkpoint keeps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// Simulated time (s) and substeps so far.
    pub t: f32,
    pub steps: u64,
    /// The largest kinetic energy so far (J) and when (s).
    pub peak_energy: f64,
    pub peak_time: f32,
    pub peak_speed: Vec<f32>,
    pub peak_thickness: Vec<f32>,
    pub peak_travel_angle: Vec<f32>,
    pub travel: TravelAngles,
    /// The scenario's `time_steps` not yet sampled, earliest first, and those sampled.
    pub pending_steps: Vec<f32>,
    pub time_steps: Vec<(f32, Vec<f32>, Vec<f32>)>,
    pub series: Vec<Sample>,
    pub snapshots: Vec<(f32, u64, SavedParticles)>,
    /// Wall time (s) spent simulating before this process took the run up.
    pub wall_time_s: f64,
}

impl RunState {
    fn new(l: &LoadedScenario, cells: usize) -> Self {
        let mut pending_steps = l.scenario.outputs.time_steps.clone();
        pending_steps.sort_by(f32::total_cmp);
        Self {
            t: 0.0,
            steps: 0,
            peak_energy: 0.0,
            peak_time: 0.0,
            peak_speed: vec![0.0; cells],
            peak_thickness: vec![0.0; cells],
            peak_travel_angle: vec![0.0; cells],
            travel: TravelAngles::new(&l.particles),
            pending_steps,
            time_steps: Vec::new(),
            series: Vec::new(),
            snapshots: Vec::new(),
            wall_time_s: 0.0,
        }
    }

    /// Why this state (read back with `sim`) cannot continue a run of `released` particles
    /// measured on `cells` raster cells, if it cannot.
    fn inconsistency(&self, sim: &SimState, released: usize, cells: usize) -> Option<String> {
        let removed = sim.counters.gone();
        let rasters = [&self.peak_speed, &self.peak_thickness, &self.peak_travel_angle].into_iter().chain(self.time_steps.iter().flat_map(|(_, a, b)| [a, b]));
        let problems = [
            (!(self.t.is_finite() && self.t >= 0.0), format!("simulated time {}", self.t)),
            (rasters.into_iter().any(|r| r.len() != cells), format!("rasters not of the terrain's {cells} cells")),
            (self.travel.followed() != Some(released), format!("travel angles not of the {released} released particles")),
            (sim.particles.len() != released, format!("{} particles of {released} released", sim.particles.len())),
            (
                sim.particles.iter().filter(|p| !p.is_alive()).count() as u64 != removed,
                format!("{removed} removed by the counters, other particles by their slots"),
            ),
            (self.snapshots.iter().any(|(_, _, p)| p.0.len() > released), "a snapshot with more particles than released".into()),
        ];
        problems.into_iter().find(|(bad, _)| *bad).map(|(_, why)| why)
    }
}

pub fn run(l: &LoadedScenario, opts: &RunOptions) -> Result<RunResult, ScenarioError> {
    let n = l.particles.len() as u32;
    let grid = grid_for(l);
    let u = build_uniform(&l.params, &grid, &l.planes, n);
    let (mut stepper, adapter) = match opts.backend {
        Backend::Cpu => (HeadlessSim::cpu(grid, n, &l.planes, u), "cpu".to_string()),
        Backend::Gpu => {
            let (device, queue, info) = headless_device().map_err(|e| ScenarioError::new(&l.file, format!("GPU path: {e} (use --cpu)")))?;
            let sim = HeadlessSim::gpu_on(device, queue, grid, n, &l.planes, u).map_err(|e| match e {
                HeadlessError::Device(e) => ScenarioError::new(&l.file, format!("GPU path: {e} (use --cpu)")),
                e => ScenarioError::new(&l.file, format!("GPU path: {e}")),
            })?;
            (sim, format!("{} ({:?}, {} {})", info.name, info.backend, info.driver, info.driver_info))
        }
    };
    if !l.resistance.is_empty() {
        stepper.set_resistance(&l.resistance).map_err(|e| ScenarioError::new(&l.file, format!("resistance: {e}")))?;
    }
    let raster = RasterGrid::new(&l.map, &l.planes);
    let fingerprint = Fingerprint::of(l, opts.backend, &u);
    let mut warnings = l.warnings.clone();
    let mut st = match opts.checkpoints.as_ref().filter(|c| c.resume) {
        Some(c) => {
            let r = checkpoint::latest(&c.dir, &fingerprint, &l.file)?;
            if let Some(why) = r.run.inconsistency(&r.sim, l.particles.len(), raster.len()) {
                return Err(ScenarioError::new(&l.file, format!("--resume {}: not this run's state: {why}", r.file.display())));
            }
            stepper.restore(&r.sim).map_err(|e| ScenarioError::new(&l.file, format!("--resume {}: {e}", r.file.display())))?;
            for why in &r.refused {
                warnings.push(format!("checkpoint refused: {why}"));
            }
            if opts.progress == Progress::Auto {
                eprintln!("resumed from {} at t = {:.2} s", r.file.display(), r.run.t);
            }
            r.run
        }
        None => {
            stepper.add(&l.particles);
            RunState::new(l, raster.len())
        }
    };

    let s = &l.scenario;
    let dt = u.dt;
    let peak_interval = s.outputs.peak_interval.unwrap_or(0.05);
    let mut chunk = ((peak_interval / dt).round() as u32).max(1);
    let snapshot_every = s.outputs.snapshots_every.filter(|&k| k > 0);
    if let Some(k) = snapshot_every {
        // A chunk that divides K, so snapshots fall on chunk boundaries.
        chunk = (1..=chunk.min(k)).rev().find(|c| k % c == 0).unwrap_or(1);
    }
    let settle_speed = s.stop_speed.unwrap_or(0.1);
    let bar = (opts.progress == Progress::Auto && std::io::stderr().is_terminal()).then(|| {
        let bar = indicatif::ProgressBar::new((s.duration * 1000.0) as u64);
        bar.set_style(indicatif::ProgressStyle::with_template("{wide_bar} {msg}").unwrap());
        bar
    });
    let started = Instant::now();
    let mut checkpointed = (Instant::now(), st.steps);
    let (mut stop_time, mut reason) = (None, "duration reached".to_string());
    let mut next_line = 0.1;
    let (start_t, start_steps) = (st.t, st.steps);
    let lost = |e: bevy_avalanche::compute::GpuReadError| ScenarioError::new(&l.file, format!("GPU path: {e}"));
    let (mut particles, mut counters) = (stepper.particles().map_err(lost)?, stepper.counters().map_err(lost)?);
    loop {
        let stopping = opts.stop.load(Ordering::Relaxed);
        if let Some(c) = &opts.checkpoints
            && let Some(every) = c.every
            && st.steps > checkpointed.1
            && (stopping || checkpointed.0.elapsed() >= every)
        {
            let at = RunState { wall_time_s: st.wall_time_s + started.elapsed().as_secs_f64(), ..st.clone() };
            // A checkpoint that cannot be written loses no work of this run: it goes on.
            if let Err(e) = stepper.state().map_err(|e| e.to_string()).and_then(|state| checkpoint::write(&c.dir, &fingerprint, state, &at)) {
                warnings.push(format!("checkpoint at t = {:.2} s not written: {e}", st.t));
            }
            checkpointed = (Instant::now(), st.steps);
        }
        let t = st.t;
        if snapshot_every.is_some_and(|k| st.steps % k as u64 == 0) {
            st.snapshots.push((t, st.steps, SavedParticles(particles.clone())));
        }
        let sample = measure(&particles, t);
        let live = || particles.iter().filter(|p| p.is_alive());
        let (speed, thickness) = (raster.speed(live()), raster.thickness(live(), l.deposit_density));
        raise(&mut st.peak_speed, &speed);
        raise(&mut st.peak_thickness, &thickness);
        if s.outputs.travel_angle {
            let tags = stepper.tags().map_err(lost)?;
            raise(&mut st.peak_travel_angle, &raster.mean(st.travel.update(&particles, &tags).into_iter()));
        }
        if st.pending_steps.first().is_some_and(|&at| at <= t + 0.5 * dt) {
            st.pending_steps.remove(0);
            st.time_steps.push((t, thickness, speed));
        }
        let energy = sample.kinetic_energy_j;
        if energy > st.peak_energy {
            (st.peak_energy, st.peak_time) = (energy, t);
        }
        st.series.push(sample);
        if stopping {
            reason = INTERRUPTED.into();
            break;
        }
        // After the release started moving: the energy has peaked and fallen since.
        if s.stop_energy > 0.0 && st.peak_energy > 0.0 && energy < s.stop_energy as f64 * st.peak_energy {
            stop_time = Some(t);
            reason = format!("kinetic energy below {} % of its peak", s.stop_energy * 100.0);
            break;
        }
        if t >= s.duration {
            break;
        }
        let k = chunk.min(((s.duration - t) / dt).ceil().max(1.0) as u32);
        stepper.step(k);
        (particles, counters) = (stepper.particles().map_err(lost)?, stepper.counters().map_err(lost)?);
        st.steps += k as u64;
        st.t += k as f32 * dt;
        let t = st.t;
        let rate = (st.steps - start_steps) as f64 / started.elapsed().as_secs_f64().max(1e-9);
        let eta = (s.duration - t).max(0.0) as f64 / dt as f64 / rate;
        let msg = format!("t = {t:6.2} / {:.2} s  {rate:7.0} steps/s  ETA {eta:4.0} s", s.duration);
        match &bar {
            Some(bar) => {
                bar.set_position((t * 1000.0) as u64);
                bar.set_message(msg);
            }
            None if opts.progress == Progress::Auto && t - start_t >= next_line * (s.duration - start_t) => {
                eprintln!("{msg}");
                next_line += 0.1;
            }
            None => {}
        }
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    let wall_time_s = st.wall_time_s + started.elapsed().as_secs_f64();
    let RunState { t, steps, peak_energy, peak_time, mut peak_speed, mut peak_thickness, mut peak_travel_angle, time_steps, series, snapshots, .. } = st;
    let snapshots = snapshots.into_iter().map(|(t, k, p)| (t, k, p.0)).collect();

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
        } else {
            moving += 1;
            mass_mov += p.mass() as f64;
        }
    }
    let deposit = raster.thickness(particles.iter().filter(|p| p.is_alive() && p.velocity().length() < deposit_speed), l.deposit_density);
    // Holes have no values.
    let holes = |grid: &mut Vec<f32>| grid.iter_mut().zip(&raster.cos_slope).filter(|(_, c)| c.is_nan()).for_each(|(v, _)| *v = f32::NAN);
    let mut peak_pressure: Vec<f32> = peak_speed.iter().map(|&v| pressure_kpa(l.deposit_density, v)).collect();
    for grid in [&mut peak_speed, &mut peak_thickness, &mut peak_pressure, &mut peak_travel_angle] {
        holes(grid);
    }
    let max = |g: &[f32]| g.iter().copied().filter(|v| !v.is_nan()).fold(0.0, f32::max);
    let thalweg = l.path.as_ref().and_then(|points| {
        let values = match s.runout.measure {
            RunoutMeasure::Pressure => &peak_pressure,
            RunoutMeasure::Thickness => &peak_thickness,
        };
        let r = super::thalweg::measure(&Thalweg::new(points.clone()), &raster, values, &l.planes, s.runout.measure, s.runout.threshold(), s.runout.half_width);
        match r {
            Some(mut r) => {
                r.runout_point = l.frame.to_map(Vec2::new(r.runout_point[0] as f32, r.runout_point[1] as f32)).to_array();
                if r.reaches_path_end {
                    warnings.push("the runout reaches the path's end: extend the path".into());
                }
                Some(r)
            }
            None => {
                warnings.push(format!("no cell's peak exceeds the runout threshold {} along the path", s.runout.threshold()));
                None
            }
        }
    });
    let summary = Summary {
        scenario: l.file.display().to_string(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        backend: opts.backend,
        adapter,
        wall_time_s,
        parameters: Resolved {
            dem: l.params.dem,
            terrain: l.params.terrain,
            particle_radius_m: s.particle_radius,
            dt_s: dt,
            substeps: steps,
            peak_interval_s: chunk as f32 * dt,
            snow_density: l.deposit_density,
        },
        warnings,
        job: None,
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
        max_flow_thickness_m: max(&peak_thickness),
        max_pressure_kpa: max(&peak_pressure),
        fall_line_runout: runout(l, &particles, deposit_speed),
        thalweg_runout: thalweg.clone(),
        time_series: series,
    };
    Ok(RunResult { summary, deposit, peak_speed, peak_thickness, peak_pressure, peak_travel_angle, thalweg, time_steps, particles, snapshots })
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
