//! The flow depth field against the released slab and between the paths, and depth-averaged
//! Voellmy friction against its steady-flow speed.

use bevy::math::{UVec3, Vec2, Vec3};
use bevy_avalanche::params::{ActiveParams, FrictionLaw, SimSettings, SnowPreset, TerrainContact};
use bevy_avalanche::sim::cpu::{CpuSim, flow_column, flow_depth};
use bevy_avalanche::sim::headless::HeadlessSim;
use bevy_avalanche::sim::layout::Particle;
use bevy_avalanche::sim::spawn::{ReleaseZone, release_particles};
use bevy_avalanche::terrain::{Heightmap, TerrainPlanes};

use crate::common::{gpu, grid, headless, uniform};

/// The flow column the earth pressure reads: on a field of counts rising linearly (10 a cell
/// along x, 3 along z) its gradient is exactly that slope, its thickness the 3 × 3 mean and its
/// reach the thickest cell; at the terrain's edge the cells beyond count as empty.
#[test]
fn the_flow_columns_gradient_is_the_slope_of_a_linear_field() {
    use bevy_avalanche::compute::constants::DEPTH_QUANTUM;
    use bevy_avalanche::sim::layout::SimUniform;
    let u = SimUniform { terrain_origin: [10.0, -4.0], terrain_cell: 2.0, terrain_dims: [8, 8], ..Default::default() };
    let depth: Vec<u32> = (0..64).map(|k| 10 * (k % 8) + 3 * (k / 8)).collect();
    let n_y = 0.8;
    let per_count = DEPTH_QUANTUM / 4.0 * n_y;
    let at = |cx: f32, cz: f32| flow_column(&u, &depth, Vec3::new(10.0 + 2.0 * cx, 0.0, -4.0 + 2.0 * cz), n_y);
    let inside = at(3.5, 4.5);
    let close = |a: f32, b: f32| (a - b).abs() <= 1e-6 * b.abs().max(1e-9);
    assert!(close(inside.gradient.x, 10.0 * per_count / 2.0) && close(inside.gradient.y, 3.0 * per_count / 2.0), "{inside:?}");
    assert!(close(inside.thickness, 42.0 * per_count) && close(inside.reach, 55.0 * per_count), "{inside:?}");
    // At x = 0 the column beyond the edge is empty: the centre column minus nothing, over 6 cells.
    let edge = at(0.5, 4.5);
    assert!(close(edge.gradient.x, (10.0 * 3.0 + 3.0 * (3.0 + 4.0 + 5.0)) * per_count / 12.0), "{edge:?}");
    assert_eq!(at(-0.5, 4.5), Default::default(), "off the terrain");
}

/// Voellmy without the earth pressure: it spreads the tests' 20 m slabs, which then thin all the
/// way (to 0.3 m in 12 s) and never settle at one depth for the steady speed to be read.
fn voellmy(mu: f32, xi: f32) -> ActiveParams {
    let terrain = TerrainContact {
        friction_law: FrictionLaw::Voellmy,
        coulomb_mu: mu,
        voellmy_xi: xi,
        attraction: 0.0,
        earth_pressure: 0.0,
        ..SnowPreset::DRY_ICY.terrain
    };
    ActiveParams::try_new(SnowPreset::DRY_ICY.dem, terrain, SimSettings::default(), 100.0).unwrap()
}

/// A slab `depth` m thick (normal to the slope) over `half` m either side of (x, 32) on a 35°
/// incline.
fn slab(length: u32, x: f32, half: Vec2, depth: f32) -> (TerrainPlanes, Vec<Particle>) {
    let map = Heightmap::inclined(length, 1.0, 35f32.to_radians());
    let planes = TerrainPlanes::from_heightmap(&Heightmap { depth: 65, heights: map.heights[..(length as usize + 1) * 65].to_vec(), ..map }, 1);
    let zone = ReleaseZone::rect(Vec2::new(x, 32.0), half, depth);
    let particles = release_particles(&zone, &planes, 0.5, u64::MAX).unwrap();
    (planes, particles)
}

#[test]
fn the_depth_field_measures_the_slab_and_the_gpu_sums_it_exactly() {
    let (planes, particles) = slab(128, 40.0, Vec2::new(12.0, 10.0), 3.0);
    let g = grid(UVec3::new(64, 64, 64));
    let a = voellmy(0.155, 4000.0);
    let u = uniform(&a, &g, &planes, particles.len() as u32);
    let mut cpu = CpuSim::new(g, particles.len() as u32);
    cpu.append(&particles);
    cpu.step(&u, &planes);
    // The slope-normal thickness of the 3 m slab, inside it.
    let n_y = 35f32.to_radians().cos();
    let h = flow_depth(&u, &cpu.depth, Vec3::new(40.0, 0.0, 32.0), n_y);
    assert!((h - 3.0).abs() < 0.03 * 3.0, "flow depth {h} m, slab 3 m");
    let outside = flow_depth(&u, &cpu.depth, Vec3::new(80.0, 0.0, 32.0), n_y);
    assert_eq!(outside, 0.0);
    // The GPU's field after the same substeps, count for count.
    let g_ = gpu();
    let mut headless = HeadlessSim::gpu_on(g_.device.clone(), g_.queue.clone(), g, particles.len() as u32, &planes, u).unwrap();
    headless.add(&particles);
    for _ in 0..4 {
        cpu.step(&u, &planes);
    }
    headless.step(5);
    let (sim, device, queue) = headless.gpu_sim().expect("the GPU path");
    let field: Vec<u32> =
        bytemuck::pod_collect_to_vec(&bevy_avalanche::compute::read_buffer_blocking(device, queue, &sim.depth, cpu.depth.len() as u64 * 4).unwrap());
    let volume = |f: &[u32]| f.iter().map(|&c| c as f64).sum::<f64>() * 1e-4;
    assert_eq!(field, cpu.depth, "the same counts in every cell");
    let released: f64 = particles.iter().map(|p| p.mass() as f64 / 300.0).sum();
    assert!((volume(&field) - released).abs() < 1e-3 * released, "the field holds the released volume");
}

#[test]
fn voellmy_flow_reaches_its_steady_speed_for_the_measured_depth() {
    let (theta, mu, xi) = (35f32.to_radians(), 0.155f32, 200.0f32);
    let (planes, particles) = slab(640, 40.0, Vec2::new(10.0, 10.0), 2.0);
    let g = grid(UVec3::new(256, 64, 64));
    let a = voellmy(mu, xi);
    let u = uniform(&a, &g, &planes, particles.len() as u32);
    let mut cpu = CpuSim::new(g, particles.len() as u32);
    cpu.append(&particles);
    for _ in 0..(12.0 / u.dt) as u32 {
        cpu.step(&u, &planes);
    }
    let live: Vec<&Particle> = cpu.particles.iter().filter(|p| p.is_alive()).collect();
    assert_eq!(live.len(), particles.len(), "nothing left the slope");
    let n_y = theta.cos();
    let speed = live.iter().map(|p| p.velocity().length()).sum::<f32>() / live.len() as f32;
    let depth = live.iter().map(|p| flow_depth(&u, &cpu.depth, p.position(), n_y)).sum::<f32>() / live.len() as f32;
    let steady = (xi * depth * (theta.sin() - mu * theta.cos())).sqrt();
    println!("Voellmy: mean speed {speed:.2} m/s, steady {steady:.2} m/s at h = {depth:.2} m");
    assert!((speed - steady).abs() < 0.1 * steady, "mean speed {speed} m/s, sqrt(ξ·h·(sin θ − μ cos θ)) = {steady} m/s at h = {depth} m");
}

/// The steady speed of samosAT on a slope θ for flow depth h (AvaFrame's constants, τ₀ = 0):
/// the u where g·sin θ equals tan δ·(1 + R_s⁰/(R_s⁰ + R_s))·g·cos θ + u²/(h·((1/κ)·ln(h/R) + B)²).
fn samosat_steady(theta: f64, tan_delta: f64, h: f64) -> f64 {
    let (g, rs0, kappa, r, b) = (9.81, 0.222, 0.43, 0.05, 4.13);
    let resist = |u: f64| {
        let rs = u * u / (g * h * theta.cos());
        tan_delta * (1.0 + rs0 / (rs0 + rs)) * g * theta.cos() + u * u / (h * ((h / r).ln() / kappa + b).powi(2))
    };
    let (mut lo, mut hi) = (0.0, 200.0);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if resist(mid) < g * theta.sin() { lo = mid } else { hi = mid }
    }
    lo
}

#[test]
fn samosat_flow_reaches_its_steady_speed_for_the_measured_depth() {
    // samosAT's turbulent term is weak, so the flow relaxes slowly: a long slab whose middle keeps
    // its depth while the speed settles (tan δ 0.3, steady near 26 m/s, relaxation ~4 s). The
    // earth pressure is off: over 20 s it would spread the slab's 20 m width off the 64 m slope.
    let (theta, mu) = (35f32.to_radians(), 0.3f32);
    let (planes, particles) = slab(640, 60.0, Vec2::new(50.0, 10.0), 2.0);
    let g = grid(UVec3::new(512, 64, 64));
    let terrain = TerrainContact { friction_law: FrictionLaw::SamosAt, coulomb_mu: mu, attraction: 0.0, earth_pressure: 0.0, ..SnowPreset::DRY_ICY.terrain };
    let a = ActiveParams::try_new(SnowPreset::DRY_ICY.dem, terrain, SimSettings::default(), 100.0).unwrap();
    let u = uniform(&a, &g, &planes, particles.len() as u32);
    let mut cpu = CpuSim::new(g, particles.len() as u32);
    cpu.append(&particles);
    for _ in 0..(20.0 / u.dt) as u32 {
        cpu.step(&u, &planes);
    }
    let mut live: Vec<&Particle> = cpu.particles.iter().filter(|p| p.is_alive()).collect();
    assert_eq!(live.len(), particles.len(), "nothing left the slope");
    live.sort_by(|a, b| a.pos_radius.x.total_cmp(&b.pos_radius.x));
    let middle = &live[live.len() / 3..2 * live.len() / 3];
    let speed = middle.iter().map(|p| p.velocity().length()).sum::<f32>() / middle.len() as f32;
    let depth = middle.iter().map(|p| flow_depth(&u, &cpu.depth, p.position(), theta.cos())).sum::<f32>() / middle.len() as f32;
    let steady = samosat_steady(theta as f64, mu as f64, depth as f64) as f32;
    println!("samosAT: mean speed {speed:.2} m/s, steady {steady:.2} m/s at h = {depth:.2} m");
    assert!((speed - steady).abs() < 0.1 * steady, "mean speed {speed} m/s, samosAT steady {steady} m/s at h = {depth} m");
}

/// A resistance area over the whole slope adds c_res·u²/h to Voellmy's deceleration, so the
/// steady speed falls to sqrt(g·h·(sin θ − μ cos θ) / (g/ξ + c_res)); and the GPU's substeps
/// over a patch of resistance match the CPU's.
#[test]
fn resistance_areas_slow_the_flow_to_their_steady_speed_on_both_paths() {
    let (theta, mu, xi, c_res) = (35f32.to_radians(), 0.155f32, 200.0f32, 0.05f32);
    let (planes, particles) = slab(640, 40.0, Vec2::new(10.0, 10.0), 2.0);
    let g = grid(UVec3::new(256, 64, 64));
    let a = voellmy(mu, xi);
    let u = uniform(&a, &g, &planes, particles.len() as u32);
    let cells = (planes.cells.x * planes.cells.y) as usize;
    let mut cpu = CpuSim::new(g, particles.len() as u32);
    cpu.append(&particles);
    cpu.resistance = vec![c_res; cells];
    for _ in 0..(12.0 / u.dt) as u32 {
        cpu.step(&u, &planes);
    }
    let live: Vec<&Particle> = cpu.particles.iter().filter(|p| p.is_alive()).collect();
    assert_eq!(live.len(), particles.len());
    let speed = live.iter().map(|p| p.velocity().length()).sum::<f32>() / live.len() as f32;
    let depth = live.iter().map(|p| flow_depth(&u, &cpu.depth, p.position(), theta.cos())).sum::<f32>() / live.len() as f32;
    let steady = (9.81 * depth * (theta.sin() - mu * theta.cos()) / (9.81 / xi + c_res)).sqrt();
    assert!((speed - steady).abs() < 0.1 * steady, "mean speed {speed} m/s, steady {steady} m/s at h = {depth} m with c_res {c_res}");

    // A patch across the slab's path, on both paths.
    let patch: Vec<f32> = (0..cells).map(|k| if (45..60).contains(&(k as u32 % planes.cells.x)) { 0.2 } else { 0.0 }).collect();
    let on = |gpu_path: bool| {
        let mut sim = headless(gpu_path, g, particles.len() as u32, &planes, u);
        sim.add(&particles);
        assert!(sim.set_resistance(&patch[1..]).is_err(), "one coefficient per terrain cell");
        sim.set_resistance(&patch).unwrap();
        sim.step(600);
        sim.particles().unwrap()
    };
    let (c, gp) = (on(false), on(true));
    let worst = c.iter().zip(&gp).map(|(a, b)| a.position().distance(b.position())).fold(0.0, f32::max);
    assert!(worst < 1e-3, "GPU and CPU {worst} m apart after 600 substeps through the patch");
    // The patch held the flow back against the same run without it.
    let mut free = CpuSim::new(g, particles.len() as u32);
    free.append(&particles);
    for _ in 0..600 {
        free.step(&u, &planes);
    }
    let front = |ps: &[Particle]| ps.iter().map(|p| p.position().x).fold(f32::MIN, f32::max);
    assert!(front(&c) < front(&free.particles) - 1.0, "front {} m with the patch, {} m without", front(&c), front(&free.particles));
}

/// The slope-normal thickness of AvaFrame's dam break at distance `s` down the slope from the
/// dam's front and time `t` (Faccanoni & Mangeney 2013, test 2, case 1.2, as AvaFrame's
/// `ana1Tests/damBreak.py` solves it): a dam `h0` thick released from rest on a slope `phi` with
/// basal friction angle `delta` onto a dry bed. Valid ahead of the fan from the dam's back.
fn dam_break_thickness(s: f64, t: f64, h0: f64, phi: f64, delta: f64) -> f64 {
    let g_z = 9.81 * phi.cos();
    let m0 = g_z * (phi.tan() - delta.tan());
    let c = (g_z * h0).sqrt();
    if s <= (0.5 * m0 * t - c) * t {
        h0
    } else if s <= (2.0 * c + 0.5 * m0 * t) * t {
        (2.0 * c - s / t + 0.5 * m0 * t).powi(2) / (9.0 * g_z)
    } else {
        0.0
    }
}

/// AvaFrame's dam break (its `avaDamBreak`: a dam 1 m thick on 22°, basal friction angle 21°,
/// onto a dry bed) in a 4 m channel between smooth walls, with frictionless contacts (the
/// shallow-water solution's isotropic pressure) and depth-averaged Coulomb friction (Voellmy at
/// its largest ξ, 10⁵ m/s²). The dam is laid 40 m long (the fan from its back does not reach the
/// compared part within 5 s), settles behind a gate with the basal friction at μ 0.42 (just above
/// tan 22°, so it holds the dam without freezing stresses into it), then the gate goes and μ drops
/// to tan 21°. Prints the centre of mass's advance against m0·t²/2 (exact for any internal
/// forces) and the mean basal friction coefficient that advance implies, the front (thickness
/// 0.1 m) and the thickness profile's relative L2 error at 5 s (`cargo test dam_break --
/// --nocapture`; about two minutes), and holds the friction within 2 % of tan δ and the L2 error
/// under 0.2. The advance magnifies any shortfall of the friction: tan 22° and tan 21° differ by
/// 5 %. The earth pressure is turned off (k = 0, where the presets have 1): with it the dam's back
/// is held by static friction, which the advance's reference assumes away (see the README).
#[test]
fn dam_break_runs_out_as_far_as_its_basal_friction_allows() {
    dam_break(false);
}

/// The same on the GPU path, held to the same tolerances (`cargo test -- --ignored
/// on_the_gpu_the_dam --nocapture`). Not in the default run: lavapipe took 29 minutes, where
/// the CPU path takes two; it printed the CPU path's advance, friction and front.
#[test]
#[ignore = "about 29 minutes on lavapipe"]
fn on_the_gpu_the_dam_break_runs_out_as_on_the_cpu() {
    dam_break(true);
}

fn dam_break(on_gpu: bool) {
    use bevy_avalanche::coupling::SnowShape;
    use bevy_avalanche::params::DemParams;
    use bevy_avalanche::sim::bodies::scene::BodyScene;
    use bevy_avalanche::sim::grid::SimGrid;
    let (phi, delta, h0, length, t_end, r) = (22f32.to_radians(), 21f32.to_radians(), 1.0f32, 40.0f32, 5.0f32, 0.125f32);
    let map = Heightmap::inclined(128, 1.0, phi);
    let planes = TerrainPlanes::from_heightmap(&Heightmap { depth: 17, heights: map.heights[..129 * 17].to_vec(), ..map }, 1);
    let (front_x, z0, width) = (50.0f32, 6.0f32, 4.0f32);
    let half = Vec2::new(0.5 * length * phi.cos(), 0.5 * width);
    let zone = ReleaseZone { radius: r, ..ReleaseZone::rect(Vec2::new(front_x - half.x, z0), half, h0) };
    let particles = release_particles(&zone, &planes, r, u64::MAX).unwrap();
    let scene = |gate: bool| {
        let mut shape_planes = Vec::new();
        let mut wall = |centre: Vec3, half: Vec3| {
            let mut b = SnowShape::Cuboid { half_extents: half }.gpu_body(&mut shape_planes);
            (b.position, b.rotation, b.friction, b.restitution) = (centre, bevy::math::Quat::IDENTITY.into(), 0.0, 0.0);
            b
        };
        let mut bodies = vec![
            wall(Vec3::new(64.0, 30.0, z0 - 0.5 * width - 1.0), Vec3::new(64.0, 40.0, 1.0)),
            wall(Vec3::new(64.0, 30.0, z0 + 0.5 * width + 1.0), Vec3::new(64.0, 40.0, 1.0)),
        ];
        if gate {
            bodies.push(wall(Vec3::new(front_x + 1.0, 30.0, z0), Vec3::new(1.0, 40.0, 0.5 * width + 2.0)));
        }
        std::sync::Arc::new(BodyScene::build(bodies, shape_planes, r, 1.0, 1e-3))
    };
    let dem = DemParams { friction: 0.0, rolling_friction: 0.0, ..SnowPreset::DRY_ICY.dem };
    let terrain = TerrainContact {
        friction_law: FrictionLaw::Voellmy,
        coulomb_mu: delta.tan(),
        voellmy_xi: 1e5,
        attraction: 0.0,
        earth_pressure: 0.0,
        ..SnowPreset::DRY_ICY.terrain
    };
    let active = |mu: f32| ActiveParams::try_new(dem, TerrainContact { coulomb_mu: mu, ..terrain }, SimSettings::default(), particles[0].mass()).unwrap();
    let n = particles.len() as u32;
    let g = SimGrid::for_particles(Vec3::new(128.0, 64.0, 16.0), 2.0 * r, n as u64);
    let u = uniform(&active(delta.tan()), &g, &planes, n);
    let mut path = headless(on_gpu, g, n, &planes, uniform(&active(0.42), &g, &planes, n));
    path.add(&particles);
    path.set_bodies(scene(true)).unwrap();
    for _ in 0..40 {
        path.step((0.25 / u.dt) as u32);
        if path.particles().unwrap().iter().map(|p| p.velocity().length()).fold(0.0, f32::max) < 0.05 {
            break;
        }
    }
    let released = path.particles().unwrap();
    path.set_bodies(scene(false)).unwrap();
    path.set_uniform(u).unwrap();
    path.step((t_end / u.dt).round() as u32);
    let live: Vec<Particle> = path.particles().unwrap().into_iter().filter(|p| p.is_alive()).collect();
    // Distance down the slope from the dam's front; thickness as released volume per area.
    let s = |p: &Particle| (p.position().x - front_x) / phi.cos();
    let mean_s = |ps: &[Particle]| ps.iter().map(|p| s(p) * p.mass()).sum::<f32>() / ps.iter().map(|p| p.mass()).sum::<f32>();
    let m0 = 9.81 * phi.cos() * (phi.tan() - delta.tan());
    let mut bins = vec![0.0f32; 80];
    for p in &live {
        let k = (s(p) + 30.0).floor();
        if (0.0..80.0).contains(&k) {
            bins[k as usize] += p.mass() / zone.density / width;
        }
    }
    let analytic = |s: f32| dam_break_thickness(s as f64, t_end as f64, h0 as f64, phi as f64, delta as f64) as f32;
    let centres = (0..80).map(|k| k as f32 - 29.5);
    let front = centres.clone().zip(&bins).filter(|(_, h)| **h >= 0.1).map(|(s, _)| s + 0.5).fold(f32::MIN, f32::max);
    let front_analytic = centres.clone().filter(|&s| analytic(s) >= 0.1).map(|s| s + 0.5).fold(f32::MIN, f32::max);
    let (err, norm) =
        centres.zip(&bins).filter(|(s, _)| *s > -20.0).fold((0.0, 0.0), |(e, m), (s, h)| (e + (h - analytic(s)).powi(2), m + analytic(s).powi(2)));
    println!("{n} particles of {r} m radius, t = {t_end} s after the release, {} path", if on_gpu { "GPU" } else { "CPU" });
    println!("| quantity | analytic | ours |");
    println!("|---|---|---|");
    let advance = mean_s(&live) - mean_s(&released);
    println!("| centre of mass advance (m) | {:.2} | {advance:.2} |", 0.5 * m0 * t_end * t_end);
    let g_z = 9.81 * phi.cos();
    println!("| mean basal friction coefficient it implies | {:.4} | {:.4} |", delta.tan(), phi.tan() - 2.0 * advance / (g_z * t_end * t_end));
    println!("| front, h ≥ 0.1 m (m from the dam) | {front_analytic:.1} | {front:.1} |");
    let l2 = (err / norm).sqrt();
    println!("| thickness profile, relative L2 error (s > −20 m) | — | {l2:.3} |");
    let mu = phi.tan() - 2.0 * advance / (g_z * t_end * t_end);
    assert!((mu - delta.tan()).abs() < 0.02 * delta.tan(), "mean basal friction {mu}, tan δ {}", delta.tan());
    assert!(l2 < 0.2, "thickness profile's relative L2 error {l2}");
}
