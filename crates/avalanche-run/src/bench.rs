//! Throughput benchmark of the simulation: a dense, touching face-centred-cubic bed (12 contacts
//! per particle) flowing down a 20° slope, on the GPU pipeline and the CPU oracle.

use std::time::Instant;

use bevy::math::{UVec3, Vec3};
use serde::Serialize;

use bevy_avalanche::compute::headless_device;
use bevy_avalanche::params::ActiveParams;
use bevy_avalanche::sim::build_uniform;
use bevy_avalanche::sim::cpu::CpuSim;
use bevy_avalanche::sim::gpu::kernels::Kernels;
use bevy_avalanche::sim::gpu::traffic::{PassTraffic, Workload, substep_traffic};
use bevy_avalanche::sim::gpu::{GpuSim, history_bytes_per_particle, state_bytes};
use bevy_avalanche::sim::grid::{CELLS_PER_SLOT, SimGrid};
use bevy_avalanche::sim::headless::HeadlessSim;
use bevy_avalanche::sim::layout::{CONTACT_GRANULAR, Particle, SimUniform};
use bevy_avalanche::sim::spawn::{DEFAULT_DENSITY, particle_mass};
use bevy_avalanche::terrain::{Heightmap, TerrainPlanes};

/// One path at one size.
#[derive(Debug, Clone, Serialize)]
pub struct PathTiming {
    pub mparticle_steps_per_s: f64,
    pub ms_per_step: f64,
    /// Hash, sort, cell ranges and reorder (ms per substep).
    pub grid_ms: f64,
    /// Forces, integration and terrain (ms per substep).
    pub forces_integrate_ms: f64,
    /// The substeps timed from the laid bed: the 2nd to the (window + 1)th (see [`WINDOW`]).
    pub window: u32,
}

#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub particles: u32,
    pub adapter: String,
    /// The GPU path (`None` where it was not timed or was refused).
    pub gpu: Option<PathTiming>,
    /// Why the GPU path refused this size (the device's limits), where it did.
    pub gpu_refused: Option<String>,
    pub cpu: Option<PathTiming>,
    /// GPU memory per particle, the grid's share included (bytes).
    pub gpu_bytes_per_particle: f64,
    /// GPU memory per particle of the granular law's contact history (bytes; 0 with the paper's).
    pub gpu_history_bytes_per_particle: f64,
    /// Whether the GPU step staged its tiles' candidates (and the traffic counts it so).
    pub gpu_staging: bool,
    /// The GPU path's largest binding at this size: what, bytes (see `GpuSim::largest_bindings`).
    pub gpu_largest_binding: (String, u64),
    /// The device's largest binding (`max_storage_buffer_binding_size`, or its largest buffer
    /// where smaller; bytes).
    pub gpu_max_binding: u64,
    /// Bytes the GPU substep reads and writes, per pass (see `sim::gpu::traffic`).
    pub gpu_traffic: Vec<PassTraffic>,
    /// Those bytes over all passes, per particle-step.
    pub gpu_bytes_per_particle_step: f64,
}

/// Bytes the GPU path reads and writes per particle-step of `particles`, all passes of `traffic`.
fn bytes_per_particle_step(traffic: &[PassTraffic], particles: u32) -> f64 {
    traffic.iter().map(|t| (t.read + t.written) as f64).sum::<f64>() / particles as f64
}

/// A wrapped grid of 2r cells 32 high with about [`CELLS_PER_SLOT`] cells per particle.
pub fn grid_for(n: u32) -> SimGrid {
    let xz = ((n as f32 * CELLS_PER_SLOT as f32 / 32.0).sqrt() as u32).next_power_of_two().clamp(16, 1024);
    SimGrid { dims: UVec3::new(xz, 32, xz), cell_size: 1.0 }
}

/// Substeps of the bed timed from where it was laid at most: what `lammps_dense_bed.sh` runs of
/// the same bed.
pub const WINDOW: u32 = 200;

/// Times `step(sim, k)` (k substeps, blocking) over the bed's first substeps from rest: each
/// window starts from `reset(sim)` and one substep, untimed (as LAMMPS builds its lists and
/// forces before its loop), then times up to [`WINDOW`] substeps, as many as fit `seconds`,
/// repeated while `seconds` last. Returns seconds per substep and the window. So a size is
/// timed over the stretch of the bed's motion LAMMPS times, not a small bed far down the slope
/// (spread out, its lists rebuilt every substep) against a large one barely started; sizes too
/// large for the whole window within `seconds` get its start.
fn time_from_bed<S>(seconds: f64, sim: &mut S, reset: impl Fn(&mut S), step: impl Fn(&mut S, u32)) -> (f64, u32) {
    reset(sim);
    step(sim, 1);
    let t = Instant::now();
    step(sim, 1);
    let one = t.elapsed().as_secs_f64().max(1e-6);
    let window = ((seconds / one) as u32).clamp(1, WINDOW);
    let (mut spent, mut substeps) = (0.0, 0u32);
    while spent < seconds && substeps < 10 * WINDOW {
        spent += time_window(sim, &reset, &step, window).0 * window as f64;
        substeps += window;
    }
    (spent / substeps as f64, window)
}

/// Times one window of `window` substeps from `reset(sim)` and one substep, untimed, as each of
/// [`time_from_bed`]'s; returns seconds per substep and the window.
fn time_window<S>(sim: &mut S, reset: impl Fn(&mut S), step: impl Fn(&mut S, u32), window: u32) -> (f64, u32) {
    let window = window.max(1);
    reset(sim);
    step(sim, 1);
    let t = Instant::now();
    step(sim, window);
    (t.elapsed().as_secs_f64() / window as f64, window)
}

/// Runs `step(k)` (k substeps, blocking) for about `seconds`; returns seconds per substep.
fn time_per_step(seconds: f64, mut step: impl FnMut(u32)) -> f64 {
    step(1);
    let t = Instant::now();
    step(1);
    let one = t.elapsed().as_secs_f64().max(1e-6);
    let k = ((seconds / one) as u32).clamp(1, 2000);
    let t = Instant::now();
    step(k);
    t.elapsed().as_secs_f64() / k as f64
}

fn timing(n: u32, (total, window): (f64, u32), grid: f64) -> PathTiming {
    PathTiming {
        window,
        mparticle_steps_per_s: n as f64 / total / 1e6,
        ms_per_step: total * 1e3,
        grid_ms: grid * 1e3,
        forces_integrate_ms: (total - grid).max(0.0) * 1e3,
    }
}

/// The GPU path's timing of the bed: whole substeps, then the grid passes alone.
#[allow(clippy::too_many_arguments)]
fn time_gpu(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    grid: SimGrid,
    n: u32,
    planes: &TerrainPlanes,
    u: SimUniform,
    particles: &[Particle],
    seconds: f64,
    kernels: &Kernels,
) -> Result<PathTiming, String> {
    let mut headless = HeadlessSim::gpu_with(device.clone(), queue.clone(), Some(kernels), grid, n, planes, u).map_err(|e| e.to_string())?;
    headless.add(particles);
    let bed = headless.state().map_err(|e| e.to_string())?;
    let restore = |headless: &mut HeadlessSim| headless.restore(&bed).expect("the bed fits the simulation it came from");
    let total = time_from_bed(seconds, &mut headless, restore, |h, k| submit(h, |sim, e| sim.encode_substeps(e, k)));
    // The grid alone, of the laid bed too (not of wherever the last window left it).
    restore(&mut headless);
    let grid_only = time_per_step(seconds / 2.0, |k| {
        submit(&mut headless, |sim, e| {
            let mut pass = e.begin_compute_pass(&Default::default());
            for _ in 0..k {
                sim.encode_grid(&mut pass);
            }
        })
    });
    Ok(timing(n, total, grid_only))
}

/// Records `encode` into one command buffer of a GPU `headless` simulation, submits it and waits.
fn submit(headless: &mut HeadlessSim, encode: impl FnOnce(&mut GpuSim, &mut wgpu::CommandEncoder)) {
    let (sim, device, queue) = headless.gpu_sim().expect("the GPU path");
    let mut encoder = device.create_command_encoder(&Default::default());
    encode(sim, &mut encoder);
    queue.submit([encoder.finish()]);
    device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
}

/// Which paths [`run_bench`] times.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Paths {
    pub gpu: bool,
    pub cpu: bool,
    /// Whether the GPU step stages its candidates (`Kernels::with_staging`); `None` for the
    /// adapter's default (`Kernels::stages_on`).
    pub gpu_staging: Option<bool>,
    /// Whether the CPU path evaluates each pair's force once where its law allows
    /// (`NeighbourLists::pairs`; the default) or every particle its own.
    pub cpu_pairs: bool,
    /// Times exactly this many CPU substeps after the untimed one (and one grid rebuild alone)
    /// instead of as many as fit the seconds: the same work from run to run, so that two runs
    /// that differ only here give an instruction count per substep under callgrind.
    pub cpu_substeps: Option<u32>,
}

/// Measures each size for about `seconds` per path and phase.
/// The dense bed on `preset`'s contact law (the paper's or the granular one).
pub fn run_bench(sizes: &[u32], seconds: f64, paths: Paths, preset: bevy_avalanche::params::SnowPreset) -> Result<Vec<BenchRow>, String> {
    let (device, queue, info) = headless_device()?;
    run_bench_on(&device, &queue, &info, sizes, seconds, paths, preset)
}

/// As [`run_bench`], on a given device: a size past its limits is refused in its row.
pub fn run_bench_on(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    info: &wgpu::AdapterInfo,
    sizes: &[u32],
    seconds: f64,
    paths: Paths,
    preset: bevy_avalanche::params::SnowPreset,
) -> Result<Vec<BenchRow>, String> {
    let active = ActiveParams { dem: preset.dem, terrain: preset.terrain, ..ActiveParams::default() };
    let staging = paths.gpu_staging.unwrap_or_else(|| Kernels::stages_on(device));
    let kernels = if paths.gpu { Some(Kernels::with_staging(device, staging).map_err(|e| e.to_string())?) } else { None };
    let mut rows = Vec::new();
    for &n in sizes {
        let (map, particles) = dense_bed(n, 0.5, 20.0);
        let planes = TerrainPlanes::from_heightmap(&map, 1);
        let grid = grid_for(n);
        let u = build_uniform(&active, &grid, &planes, n);
        // A size past the device's limits is a row that says so, not the end of the benchmark.
        let (gpu, gpu_refused) = match kernels.as_ref().map(|k| time_gpu(device, queue, grid, n, &planes, u, &particles, seconds, k)) {
            Some(Err(why)) => (None, Some(why)),
            timed => (timed.and_then(Result::ok), None),
        };
        let cpu = paths.cpu.then(|| {
            let mut cpu = HeadlessSim::cpu(grid, n, &planes, u);
            cpu.add(&particles);
            cpu.cpu_sim().expect("the CPU path").lists.pairs = paths.cpu_pairs;
            let bed = cpu.state().expect("the CPU path's state");
            let restore = |cpu: &mut HeadlessSim| cpu.restore(&bed).expect("the bed fits the simulation it came from");
            let total = match paths.cpu_substeps {
                Some(k) => time_window(&mut cpu, restore, |cpu, k| cpu.step(k), k),
                None => time_from_bed(seconds, &mut cpu, restore, |cpu, k| cpu.step(k)),
            };
            restore(&mut cpu);
            let oracle = cpu.cpu_sim().expect("the CPU path");
            let grid_only = match paths.cpu_substeps {
                Some(_) => {
                    let t = Instant::now();
                    oracle.build_grid();
                    t.elapsed().as_secs_f64()
                }
                None => time_per_step(seconds / 2.0, |k| (0..k).for_each(|_| oracle.build_grid())),
            };
            timing(n, total, grid_only)
        });
        // The traffic of the bed's second substep (the oracle counts the gather's candidates and
        // the searches of the history the first left: they would meet an empty one in the first).
        let mut oracle = CpuSim::new(grid, n);
        oracle.append(&particles);
        oracle.step(&u, &planes);
        let gpu_traffic = substep_traffic(&Workload::of(&mut oracle, &u, staging));
        let max_binding = bevy_avalanche::compute::max_binding(device);
        let bindings = GpuSim::largest_bindings(&grid, n, u.contact_model == CONTACT_GRANULAR, max_binding);
        let (what, bytes) = bindings.into_iter().max_by_key(|&(_, bytes)| bytes).unwrap_or(("none", 0));
        rows.push(BenchRow {
            particles: n,
            adapter: info.name.clone(),
            gpu,
            gpu_refused,
            cpu,
            gpu_staging: staging,
            gpu_bytes_per_particle: state_bytes(&grid, n) as f64 / n as f64,
            gpu_history_bytes_per_particle: if u.contact_model == CONTACT_GRANULAR { history_bytes_per_particle() as f64 } else { 0.0 },
            gpu_bytes_per_particle_step: bytes_per_particle_step(&gpu_traffic, n),
            gpu_largest_binding: (what.to_owned(), bytes),
            gpu_max_binding: max_binding,
            gpu_traffic,
        });
    }
    Ok(rows)
}

/// The rows as a table.
pub fn table(rows: &[BenchRow]) -> String {
    let mut s = format!(
        "{:>9} | {:>9} {:>8} {:>8} {:>8} | {:>9} {:>8} {:>8} {:>8} | {:>7} | {:>6}\n",
        "particles", "GPU Mps/s", "ms/step", "grid", "forces", "CPU Mps/s", "ms/step", "grid", "forces", "GPU/CPU", "B/part"
    );
    let cells = |t: Option<&PathTiming>| {
        t.map_or(format!("{:>9} {:>8} {:>8} {:>8}", "-", "-", "-", "-"), |t| {
            format!("{:>9.3} {:>8.2} {:>8.2} {:>8.2}", t.mparticle_steps_per_s, t.ms_per_step, t.grid_ms, t.forces_integrate_ms)
        })
    };
    for r in rows {
        let ratio = r.cpu.as_ref().zip(r.gpu.as_ref()).map_or("-".into(), |(c, g)| format!("{:.2}", c.ms_per_step / g.ms_per_step));
        s += &format!("{:>9} | {} | {} | {ratio:>7} | {:>6.1}\n", r.particles, cells(r.gpu.as_ref()), cells(r.cpu.as_ref()), r.gpu_bytes_per_particle);
    }
    let window = |t: Option<&PathTiming>| t.map_or("-".into(), |t| t.window.to_string());
    let windows: Vec<String> = rows.iter().map(|r| format!("{} GPU {} CPU {}", r.particles, window(r.gpu.as_ref()), window(r.cpu.as_ref()))).collect();
    s += &format!("substeps timed from the laid bed, after one untimed (at most {WINDOW}): {}\n", windows.join(" · "));
    let bindings: Vec<String> = rows.iter().map(|r| format!("{} {} {} B", r.particles, r.gpu_largest_binding.0, r.gpu_largest_binding.1)).collect();
    if let Some(r) = rows.first() {
        s += &format!("largest GPU binding of the device's {} B: {}\n", r.gpu_max_binding, bindings.join(" · "));
    }
    for r in rows {
        if let Some(why) = &r.gpu_refused {
            s += &format!("{:>9}: the GPU path refused it: {why}\n", r.particles);
        }
    }
    s
}

/// The GPU substep's traffic per particle-step, pass by pass, as a table.
pub fn traffic_table(rows: &[BenchRow]) -> String {
    let Some(first) = rows.first() else { return String::new() };
    let passes: Vec<&str> = first.gpu_traffic.iter().map(|t| t.pass).collect();
    let mut s = format!("{:>9} |", "particles");
    for p in &passes {
        s += &format!(" {:>13} |", format!("{p} B r/w"));
    }
    s += &format!(" {:>9}\n", "B/p-step");
    for r in rows {
        s += &format!("{:>9} |", r.particles);
        for t in &r.gpu_traffic {
            let n = r.particles as f64;
            s += &format!(" {:>13} |", format!("{:.0}/{:.0}", t.read as f64 / n, t.written as f64 / n));
        }
        s += &format!(" {:>9.0}\n", r.gpu_bytes_per_particle_step);
    }
    s
}

/// The coupling's cost: the dense bed with and without `slates` ice slates (hexagonal prisms,
/// 1.2 m across the corners, dynamic) lying on its surface in a square patch at its centre.
#[derive(Debug, Clone, Serialize)]
pub struct CouplingRow {
    pub particles: u32,
    pub slates: u32,
    /// Particles whose broad-phase column lists a slate.
    pub particles_near_slates: u32,
    pub without: PathTiming,
    pub with: PathTiming,
}

/// Hexagonal slates on the bed's top surface, tilted with the slope.
pub fn slates_on_bed(
    particles: &[bevy_avalanche::sim::layout::Particle],
    slope_deg: f32,
    slates: u32,
) -> (Vec<bevy_avalanche::sim::bodies::layout::GpuBody>, Vec<bevy::math::Vec4>) {
    use bevy::math::{Quat, Vec2, Vec3, Vec4};
    use bevy_avalanche::coupling::SnowShape;
    use bevy_avalanche::sim::bodies::layout::BODY_DYNAMIC;
    let theta = slope_deg.to_radians();
    let normal = Vec3::new(theta.sin(), theta.cos(), 0.0);
    let rotation = Quat::from_rotation_arc(Vec3::Y, normal);
    let (lo, hi) =
        particles.iter().fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), p| (lo.min(p.position()), hi.max(p.position())));
    let centre = (lo + hi) * 0.5;
    let top = particles.iter().map(|p| p.position().dot(normal)).fold(f32::NEG_INFINITY, f32::max) + 0.5;
    let outline: Vec<Vec2> = (0..6).map(|k| Vec2::from_angle(-(k as f32) * std::f32::consts::FRAC_PI_3) * 1.2).collect();
    let shape = SnowShape::prism(&outline, 0.3).expect("a hexagon is convex");
    let side = (slates as f32).sqrt().ceil() as u32;
    let tangent = rotation * Vec3::X;
    let (mut bodies, mut planes) = (Vec::new(), Vec::new());
    for k in 0..slates {
        let (i, j) = ((k % side) as f32 - 0.5 * side as f32, (k / side) as f32 - 0.5 * side as f32);
        let on_plane = centre + tangent * (i * 2.2) + Vec3::Z * (j * 2.2);
        let mut b = shape.gpu_body(&mut planes);
        b.position = on_plane + normal * (top + 0.3 - on_plane.dot(normal));
        b.rotation = Vec4::from(rotation);
        b.friction = 0.1;
        b.flags = BODY_DYNAMIC;
        bodies.push(b);
    }
    (bodies, planes)
}

/// Times the GPU substep of the dense bed of `n` particles without and with `slates` slates.
pub fn run_coupling_bench(n: u32, slates: u32, seconds: f64) -> Result<CouplingRow, String> {
    use bevy_avalanche::sim::bodies::scene::BodyScene;
    let (device, queue, _) = headless_device()?;
    let (map, particles) = dense_bed(n, 0.5, 20.0);
    let planes = TerrainPlanes::from_heightmap(&map, 1);
    let grid = grid_for(n);
    let u = build_uniform(&ActiveParams::default(), &grid, &planes, n);
    let (bodies, body_planes) = slates_on_bed(&particles, 20.0, slates);
    let coupling = bevy_avalanche::coupling::SnowCoupling::default();
    let scene = BodyScene::build(bodies, body_planes, 0.5, coupling.broad_cell, coupling.impulse_quantum);
    let near = particles.iter().filter(|p| !scene.candidates(p.position()).is_empty()).count() as u32;
    let time = |scene: &BodyScene| -> Result<PathTiming, String> {
        let mut headless = HeadlessSim::gpu_on(device.clone(), queue.clone(), grid, n, &planes, u).map_err(|e| e.to_string())?;
        headless.add(&particles);
        let bed = headless.state().map_err(|e| e.to_string())?;
        let (sim, device, queue) = headless.gpu_sim().expect("the GPU path");
        sim.upload_bodies(device, queue, scene).map_err(|e| e.to_string())?;
        let restore = |headless: &mut HeadlessSim| headless.restore(&bed).expect("the bed fits the simulation it came from");
        let total = time_from_bed(seconds, &mut headless, restore, |h, k| submit(h, |sim, e| sim.encode_substeps(e, k)));
        Ok(timing(n, total, 0.0))
    };
    let without = time(&BodyScene::default())?;
    let with = time(&scene)?;
    Ok(CouplingRow { particles: n, slates, particles_near_slates: near, without, with })
}

/// A dense, touching bed for benchmarks: about `n` particles of radius `r` packed face-centred
/// cubic (12 contacts each, overlap 0.5 % of the diameter) on a plane inclined by `slope_deg`
/// falling along +x, with room below to flow. Returns the terrain and the particles.
pub fn dense_bed(n: u32, r: f32, slope_deg: f32) -> (Heightmap, Vec<Particle>) {
    let d = 2.0 * r * 0.995;
    let a = d * std::f32::consts::SQRT_2;
    let layers = 4u32;
    let side = ((n as f32 / (4.0 * layers as f32)).sqrt().ceil() as u32).max(1);
    let extent = side as f32 * a;
    let cells = ((extent * 1.6 + 24.0) as u32).max(32);
    let theta = slope_deg.to_radians();
    let map = Heightmap::inclined(cells, 1.0, theta);
    let top = cells as f32 * theta.tan();
    let (u, normal) = (Vec3::new(theta.cos(), -theta.sin(), 0.0), Vec3::new(theta.sin(), theta.cos(), 0.0));
    let origin = Vec3::new(6.0, top - 6.0 * theta.tan(), 0.5 * (cells as f32 - extent)) + normal * r * 1.01;
    let basis = [Vec3::ZERO, Vec3::new(0.5, 0.5, 0.0), Vec3::new(0.5, 0.0, 0.5), Vec3::new(0.0, 0.5, 0.5)];
    let mass = particle_mass(r, DEFAULT_DENSITY);
    let mut out = Vec::with_capacity(n as usize);
    'fill: for k in 0..layers {
        for j in 0..side {
            for i in 0..side {
                for b in basis {
                    if out.len() as u32 == n {
                        break 'fill;
                    }
                    let l = (Vec3::new(i as f32, k as f32, j as f32) + b) * a;
                    out.push(Particle::new(origin + u * l.x + normal * l.y + Vec3::Z * l.z, Vec3::ZERO, r, mass));
                }
            }
        }
    }
    (map, out)
}

/// What baking saves: the frame time with one slab moving beside nine earlier releases, baked
/// into the deposit or left resting as particles, against one slab alone.
#[derive(Debug, Clone, Serialize)]
pub struct BakingRow {
    /// Particles per slab.
    pub slab: u32,
    /// Substeps per frame (a 60 Hz frame).
    pub substeps_per_frame: u32,
    /// ms per frame: one release; ten with nine baked; ten with nine resting (no baking).
    pub gpu_ms: [f64; 3],
    pub cpu_ms: Option<[f64; 3]>,
}

/// A block of `n` particles of radius 0.5 (4 layers, spacing 1.002 m) with its near corner at
/// `corner` on flat ground at y = 0.
fn slab_at(n: u32, corner: Vec3) -> Vec<Particle> {
    let side = ((n as f32 / 4.0).sqrt().ceil() as u32).max(1);
    let mass = particle_mass(0.5, DEFAULT_DENSITY);
    (0..n)
        .map(|i| (i % side, i / side % side, i / (side * side)))
        .map(|(x, z, y)| {
            let at = corner + Vec3::new(x as f32, y as f32 + 0.501, z as f32) * 1.002;
            Particle::new(at, Vec3::ZERO, 0.5, mass)
        })
        .collect()
}

/// Times frames of a slab of `slab` particles dropped 2 m onto flat ground, for about `seconds`
/// per case: alone, beside nine settled slabs baked into the deposit, and beside the same nine
/// resting as particles; on the GPU and (`with_cpu`) the CPU path. The nine are one settled slab
/// copied, so preparing them costs one settling.
pub fn run_baking_bench(slab: u32, seconds: f64, with_cpu: bool) -> Result<BakingRow, String> {
    use bevy_avalanche::params::SnowPreset;
    use bevy_avalanche::sim::deposit::SnowBaking;
    let active = ActiveParams { dem: SnowPreset::DRY_ICY.dem, terrain: SnowPreset::DRY_ICY.terrain, ..ActiveParams::default() };
    let side = ((slab as f32 / 4.0).sqrt().ceil() as u32).max(1) as f32 + 8.0;
    let planes = TerrainPlanes::from_heightmap(&Heightmap::flat((5.0 * side) as u32 + 2, 1.0, 0.0), 1);
    let corner = |k: u32| Vec3::new(1.0 + (k % 5) as f32 * side, 0.0, 1.0 + (k / 5) as f32 * side);
    let grid = grid_for(10 * slab);
    let mut u = build_uniform(&active, &grid, &planes, 10 * slab);
    SnowBaking::write_uniform(Some(&SnowBaking::default()), &mut u);
    let frame = ((1.0 / 60.0) / u.dt).round().max(1.0) as u32;
    let (device, queue, _) = headless_device()?;
    // One slab settled (3 s), copied to nine places.
    let settled = {
        let mut sim = HeadlessSim::cpu(grid, slab, &planes, SimUniform { bake_time: 0.0, ..u });
        sim.add(&slab_at(slab, corner(0)));
        sim.step((3.0 / u.dt) as u32);
        sim.particles().map_err(|e| e.to_string())?
    };
    let resting: Vec<Particle> = (1..10u32)
        .flat_map(|k| {
            let shift = corner(k) - corner(0);
            settled.iter().map(move |p| Particle { pos_radius: p.pos_radius + shift.extend(0.0), ..*p })
        })
        .collect();
    let moving = slab_at(slab, corner(0) + Vec3::Y * 2.0);
    let case = |mut sim: HeadlessSim, earlier: Option<bool>| -> f64 {
        if let Some(bake) = earlier {
            sim.add(&resting);
            if bake {
                // Long enough for the copies' rest clocks to run out.
                sim.step((1.5 * u.bake_time / u.dt) as u32);
                sim.bake();
                assert_eq!(sim.counters().expect("the counters read back").baked as usize, resting.len(), "the nine earlier slabs baked");
                // A substep sorts the baked particles last; the moving slab takes their slots.
                sim.step(1);
                sim.recycle().expect("the particles read back");
            } else {
                let mut plain = *sim.uniform();
                plain.bake_time = 0.0;
                sim.set_uniform(plain).ok();
            }
        }
        sim.add(&moving);
        time_per_step(seconds, |k| {
            for _ in 0..k {
                sim.step(frame);
                sim.bake();
            }
            // Waits for the GPU; a lost device shows in the next read.
            let _ = sim.counters();
        })
    };
    let gpu = |earlier| -> Result<f64, String> {
        let sim = HeadlessSim::gpu_on(device.clone(), queue.clone(), grid, 10 * slab, &planes, u).map_err(|e| e.to_string())?;
        Ok(case(sim, earlier) * 1e3)
    };
    let gpu_ms = [gpu(None)?, gpu(Some(true))?, gpu(Some(false))?];
    let cpu_ms = with_cpu.then(|| [None, Some(true), Some(false)].map(|earlier| case(HeadlessSim::cpu(grid, 10 * slab, &planes, u), earlier) * 1e3));
    Ok(BakingRow { slab, substeps_per_frame: frame, gpu_ms, cpu_ms })
}
