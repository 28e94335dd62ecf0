//! Particles against rigid bodies: deflection without penetration, momentum given to a free
//! body, the momentum balance, and agreement of the GPU kernels with the CPU oracle.

use bevy::math::{UVec3, Vec3, Vec4};
use bevy_avalanche::compute::read_buffer_blocking;
use bevy_avalanche::coupling::SnowShape;
use bevy_avalanche::params::{ActiveParams, SimSettings};
use bevy_avalanche::sim::bodies::contact::body_distance;
use bevy_avalanche::sim::bodies::layout::{BODY_DYNAMIC, BodyImpulse, GpuBody};
use bevy_avalanche::sim::bodies::scene::BodyScene;
use bevy_avalanche::sim::cpu::CpuSim;
use bevy_avalanche::sim::headless::HeadlessSim;
use bevy_avalanche::sim::layout::{Particle, SimUniform};
use bevy_avalanche::terrain::TerrainPlanes;

use crate::common::{flat, gpu, grid, particle, uniform};

const QUANTUM: f32 = 1e-3;
const SPEED: f32 = 8.0;

/// A box of half extents (1.5, 2, 3) at (30, 4, 32), turned 20° about y, static or free.
fn box_scene(dynamic: bool) -> BodyScene {
    let mut shape_planes = Vec::new();
    let mut b = SnowShape::Cuboid { half_extents: Vec3::new(1.5, 2.0, 3.0) }.gpu_body(&mut shape_planes);
    b.position = Vec3::new(30.0, 4.0, 32.0);
    b.rotation = Vec4::from(bevy::math::Quat::from_rotation_y(20f32.to_radians()));
    b.friction = 0.3;
    b.restitution = 0.1;
    b.flags = if dynamic { BODY_DYNAMIC } else { 0 };
    BodyScene::build(vec![GpuBody::default(), b], shape_planes, 0.5, 1.0, QUANTUM)
}

/// A sheet of particles moving +x at `SPEED` above the ground, one per lane, not touching, aimed
/// at the box (z 25..38 covers it and some lanes pass beside it).
fn stream() -> Vec<Particle> {
    let mut out = Vec::new();
    for iy in 0..3 {
        for iz in 0..11 {
            let p = Vec3::new(22.0 + 0.3 * iz as f32, 3.0 + 1.2 * iy as f32, 25.0 + 1.3 * iz as f32);
            out.push(particle(p, Vec3::new(SPEED, 0.0, 0.0)));
        }
    }
    out
}

fn weightless(planes: &TerrainPlanes, n: usize) -> SimUniform {
    let active = ActiveParams { settings: SimSettings { gravity: Vec3::ZERO, ..Default::default() }, ..Default::default() };
    uniform(&active, &grid(UVec3::new(64, 16, 64)), planes, n as u32)
}

/// Runs `chunks × per_chunk` substeps on the CPU, calling `check` after every substep.
fn cpu_run(
    planes: &TerrainPlanes,
    scene: &BodyScene,
    particles: &[Particle],
    steps: u32,
    mut check: impl FnMut(&[Particle]),
) -> (Vec<Particle>, Vec<BodyImpulse>) {
    let u = weightless(planes, particles.len());
    let mut cpu = CpuSim::new(grid(UVec3::new(64, 16, 64)), particles.len() as u32);
    cpu.append(particles);
    cpu.bodies = std::sync::Arc::new(scene.clone());
    for _ in 0..steps {
        cpu.step(&u, planes);
        check(&cpu.particles);
    }
    let impulses = cpu.take_impulses();
    (cpu.particles, impulses)
}

/// Runs `steps` substeps on the GPU in chunks of `chunk`, calling `check` after every chunk.
fn gpu_run(
    planes: &TerrainPlanes,
    scene: &BodyScene,
    particles: &[Particle],
    steps: u32,
    chunk: u32,
    mut check: impl FnMut(&[Particle]),
) -> (Vec<Particle>, Vec<BodyImpulse>) {
    let g = gpu();
    let n = particles.len() as u32;
    let u = weightless(planes, particles.len());
    let mut sim = HeadlessSim::gpu_on(g.device.clone(), g.queue.clone(), grid(UVec3::new(64, 16, 64)), n, planes, u).expect("GpuSim");
    let (gpu_sim, device, queue) = sim.gpu_sim().expect("the GPU path");
    gpu_sim.upload_bodies(device, queue, scene).expect("bodies fit");
    sim.add(particles);
    for _ in 0..steps / chunk {
        sim.step(chunk);
        check(&sim.particles().unwrap());
    }
    let (gpu_sim, device, queue) = sim.gpu_sim().expect("the GPU path");
    let impulses = bytemuck::pod_collect_to_vec(&read_buffer_blocking(device, queue, &gpu_sim.bodies.impulses, gpu_sim.bodies.impulse_bytes()).unwrap());
    (sim.particles().unwrap(), impulses)
}

fn assert_outside(scene: &BodyScene, particles: &[Particle]) {
    let b = &scene.bodies[1];
    for p in particles.iter().filter(|p| p.is_alive()) {
        let (_, d) = body_distance(b, &scene.planes, p.position());
        assert!(d > p.radius() - 2e-3, "particle at {} is {d} m from the box surface (radius {})", p.position(), p.radius());
    }
}

/// Particles in the box's shadow: behind it, within its height and width (less a margin).
fn in_shadow(scene: &BodyScene, particles: &[Particle]) -> usize {
    let b = &scene.bodies[1];
    particles
        .iter()
        .filter(|p| {
            let local = b.rotation().inverse() * (p.position() - b.position);
            p.is_alive() && local.x > 1.5 && local.y.abs() < 2.0 && local.z.abs() < 2.5
        })
        .count()
}

#[test]
fn a_stream_is_deflected_by_a_fixed_box_and_never_ends_inside_it() {
    let planes = flat(64);
    let scene = box_scene(false);
    let start = stream();
    let steps = 400;
    let (cpu, cpu_impulses) = cpu_run(&planes, &scene, &start, steps, |ps| assert_outside(&scene, ps));
    let (gpu, _) = gpu_run(&planes, &scene, &start, steps, 20, |ps| assert_outside(&scene, ps));
    assert!(cpu_impulses.iter().all(|i| *i == BodyImpulse::default()), "a static body sums nothing");
    // Without the box the stream fills its shadow; with it, the shadow stays empty while the
    // lanes beside it fly on at full speed.
    let (free, _) = cpu_run(&planes, &BodyScene::build(Vec::new(), Vec::new(), 0.5, 4.0, QUANTUM), &start, steps, |_| {});
    assert!(in_shadow(&scene, &free) >= 9, "{} in the shadow without the box", in_shadow(&scene, &free));
    for particles in [&cpu, &gpu] {
        assert!(particles.iter().all(Particle::is_alive));
        assert_eq!(in_shadow(&scene, particles), 0, "snow passed through the box");
        let clear = particles.iter().filter(|p| p.velocity().x > 0.99 * SPEED).count();
        assert!((6..=12).contains(&clear), "{clear} particles kept their speed");
        assert!(momentum(particles).x < 0.7 * momentum(&start).x, "the box took the stream's momentum");
    }
    // The paths agree through the first impacts (rounding then grows with every bounce).
    let (cpu, _) = cpu_run(&planes, &scene, &start, 200, |_| {});
    let (gpu, _) = gpu_run(&planes, &scene, &start, 200, 200, |_| {});
    assert!(cpu.iter().any(|p| p.velocity().x < 0.5 * SPEED), "impacts happened by then");
    assert!(max_distance(&gpu, &cpu) < 1e-3, "GPU vs CPU: {} m", max_distance(&gpu, &cpu));
}

/// Grid order differs between the paths: the largest distance from a GPU particle to the nearest
/// CPU one.
fn max_distance(gpu: &[Particle], cpu: &[Particle]) -> f32 {
    gpu.iter().map(|p| cpu.iter().map(|q| q.position().distance(p.position())).fold(f32::INFINITY, f32::min)).fold(0.0, f32::max)
}

fn momentum(particles: &[Particle]) -> Vec3 {
    particles.iter().map(|p| p.velocity() * p.mass()).sum()
}

#[test]
fn a_free_body_gains_the_momentum_the_stream_loses() {
    let planes = flat(64);
    let scene = box_scene(true);
    let start = stream();
    let steps = 240;
    let (cpu, cpu_impulses) = cpu_run(&planes, &scene, &start, steps, |_| {});
    let (gpu, gpu_impulses) = gpu_run(&planes, &scene, &start, steps, 40, |_| {});
    for (name, particles, impulses) in [("cpu", &cpu, &cpu_impulses), ("gpu", &gpu, &gpu_impulses)] {
        assert_eq!(impulses.len(), 2, "{name}");
        assert_eq!(impulses[0], BodyImpulse::default(), "{name}: the empty slot");
        let (linear, _) = impulses[1].to_world(QUANTUM);
        let lost = momentum(&start) - momentum(particles);
        let contacts = impulses[1].contacts as f32;
        // Rounding: each contact's share is within half a quantum per component.
        let tolerance = 0.5 * QUANTUM * contacts + 1e-3 * lost.length();
        assert!(linear.x > 0.2 * momentum(&start).x, "{name}: body got {linear} of {}", momentum(&start));
        assert!(linear.x > 3.0 * linear.y.abs(), "{name}: along the stream: {linear}");
        assert!((linear - lost).abs().max_element() < tolerance, "{name}: body {linear}, snow lost {lost}, tolerance {tolerance}");
    }
    let (c, g) = (cpu_impulses[1].to_world(QUANTUM).0, gpu_impulses[1].to_world(QUANTUM).0);
    assert!((c - g).length() < 1e-3 * c.length() + 0.01, "cpu {c} vs gpu {g}");
}

#[test]
fn angular_impulse_is_the_moment_of_the_contacts() {
    // A sphere hit off-centre: the moment about its centre is r × J, so a stream passing above
    // the centre and pushing +x spins it about −z.
    let planes = flat(64);
    let mut shape_planes = Vec::new();
    let mut b = SnowShape::Sphere { radius: 2.0 }.gpu_body(&mut shape_planes);
    b.position = Vec3::new(30.0, 4.0, 32.0);
    b.rotation = Vec4::W;
    b.friction = 0.5;
    b.flags = BODY_DYNAMIC;
    let scene = BodyScene::build(vec![b], shape_planes, 0.5, 4.0, QUANTUM);
    let start: Vec<Particle> = (0..5).map(|k| particle(Vec3::new(24.0 - 1.2 * k as f32, 5.5, 32.0), Vec3::new(SPEED, 0.0, 0.0))).collect();
    let (_, impulses) = cpu_run(&planes, &scene, &start, 200, |_| {});
    let (linear, angular) = impulses[0].to_world(QUANTUM);
    assert!(linear.x > 0.0 && linear.y < 0.0, "{linear}: pushed along +x and down");
    assert!(angular.z < 0.0 && angular.x.abs() < 0.05 * angular.z.abs(), "{angular}");
}

#[test]
fn shapes_report_signed_distances() {
    let mut planes = Vec::new();
    let mut capsule = SnowShape::Capsule { half_height: 2.0, radius: 0.5 }.gpu_body(&mut planes);
    capsule.rotation = Vec4::W;
    assert!((body_distance(&capsule, &planes, Vec3::new(1.5, 1.0, 0.0)).1 - 1.0).abs() < 1e-6);
    assert!((body_distance(&capsule, &planes, Vec3::new(0.0, 3.5, 0.0)).1 - 1.0).abs() < 1e-6);
    let prism = SnowShape::prism(
        &[bevy::math::Vec2::new(-1.0, -1.0), bevy::math::Vec2::new(-1.0, 1.0), bevy::math::Vec2::new(1.0, 1.0), bevy::math::Vec2::new(1.0, -1.0)],
        0.5,
    )
    .expect("a square is convex");
    let mut prism_body = prism.gpu_body(&mut planes);
    prism_body.rotation = Vec4::W;
    let (n, d) = body_distance(&prism_body, &planes, Vec3::new(0.0, 0.0, 3.0));
    assert!((d - 2.0).abs() < 1e-6 && n.z > 0.99, "{n} {d}");
    let (n, d) = body_distance(&prism_body, &planes, Vec3::new(0.0, 0.2, 0.0));
    assert!((d + 0.3).abs() < 1e-6 && n.y > 0.99, "inside, nearest the top: {n} {d}");
    assert!(SnowShape::prism(&[bevy::math::Vec2::ZERO, bevy::math::Vec2::X, bevy::math::Vec2::X * 2.0], 1.0).is_none(), "degenerate");
}

#[test]
fn the_broad_phase_covers_exactly_where_bodies_reach() {
    let empty = BodyScene::build(vec![GpuBody::default(); 3], Vec::new(), 0.5, 1.0, QUANTUM);
    assert_eq!(empty.uniform.broad_dims, [0, 0], "no live body: no columns");
    assert!(empty.candidates(Vec3::ZERO).is_empty());
    let scene = box_scene(true);
    let b = scene.bodies[1];
    let reach = b.bound + 0.5;
    let mut rng = crate::common::Rng(7);
    for _ in 0..2000 {
        let p = b.position + rng.vec3(Vec3::splat(-2.0 * reach), Vec3::splat(2.0 * reach));
        let listed = scene.candidates(p).contains(&1);
        let xz = (p - b.position).with_y(0.0).abs();
        if xz.max_element() < reach - 1e-3 {
            assert!(listed, "{p} lies within the box's reach");
        }
        if xz.max_element() > reach + 1.0 + 1e-3 {
            assert!(!listed, "{p} lies a column beyond the box's reach");
        }
    }
}
