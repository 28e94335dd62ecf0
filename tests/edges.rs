//! Edges of the valid input: no particle and one, a terrain of one cell and one of 16,384 cells a
//! side, the spring stiffness at both ends of its range, and Δt at its stability limit.

use bevy::math::{UVec3, Vec3};
use bevy_avalanche::compute::max_binding;
use bevy_avalanche::params::{ActiveParams, ContactModel, DemParams, SimSettings, TerrainContact, ranges};
use bevy_avalanche::sim::gpu::GpuSimError;
use bevy_avalanche::sim::grid::SimGrid;
use bevy_avalanche::sim::headless::{HeadlessError, HeadlessSim};
use bevy_avalanche::sim::layout::Particle;
use bevy_avalanche::terrain::{Heightmap, TerrainPlanes};

use crate::common::{flat, gpu, grid, particle, uniform};

/// Both paths on `planes` with `particles`, each stepped `steps` times: the GPU's, then the CPU's.
fn both<'a>(planes: &'a TerrainPlanes, g: SimGrid, active: &ActiveParams, particles: &[Particle], steps: u32) -> [HeadlessSim<'a>; 2] {
    let u = uniform(active, &g, planes, particles.len() as u32);
    let capacity = particles.len().max(1) as u32;
    let gp = gpu();
    let mut sims =
        [HeadlessSim::gpu_on(gp.device.clone(), gp.queue.clone(), g, capacity, planes, u).expect("a GPU simulation"), HeadlessSim::cpu(g, capacity, planes, u)];
    for sim in &mut sims {
        sim.add(particles);
        sim.step(steps);
    }
    sims
}

#[test]
fn no_particle_and_one_particle_step_on_both_paths() {
    let planes = flat(16);
    let g = grid(UVec3::splat(8));
    let active = ActiveParams::default();
    for sim in both(&planes, g, &active, &[], 20) {
        assert!(sim.particles().expect("read back").is_empty());
        assert_eq!(sim.counters().expect("read back").gone(), 0);
    }
    // One particle dropped from 2 m comes to rest on the ground, the same on both paths.
    let one = [particle(Vec3::new(8.3, 2.0, 8.6), Vec3::ZERO)];
    let [gpu_sim, cpu_sim] = both(&planes, g, &active, &one, 1500);
    let (a, b) = (gpu_sim.particles().expect("read back")[0], cpu_sim.particles().expect("read back")[0]);
    assert!((a.position().y - 0.5).abs() < 0.02 && a.velocity().length() < 0.05, "rests on the ground: {:?}", a.position());
    assert!(a.position().distance(b.position()) < 1e-4, "{:?} vs {:?}", a.position(), b.position());
}

#[test]
fn a_terrain_of_one_cell_holds_a_particle_and_removes_one_beside_it() {
    let planes = flat(1);
    let g = grid(UVec3::splat(4));
    let on = particle(Vec3::new(0.5, 1.0, 0.5), Vec3::ZERO);
    let off = particle(Vec3::new(0.5, 1.0, 3.5), Vec3::ZERO);
    for sim in both(&planes, g, &ActiveParams::default(), &[on, off], 600) {
        let particles = sim.particles().expect("read back");
        let live: Vec<_> = particles.iter().filter(|p| p.is_alive()).collect();
        assert_eq!(live.len(), 1, "the one beside the terrain is removed");
        assert!((live[0].position().y - 0.5).abs() < 0.02, "{:?}", live[0].position());
        assert_eq!(sim.counters().expect("read back").removed_outside, 1);
    }
}

/// 16,384 cells a side (the largest heightmap, 1 GiB of heights): the CPU path holds a particle
/// on it; the GPU path does so too where the device binds the heights, and else refuses them
/// naming the buffer.
#[test]
fn the_largest_terrain_runs_on_the_cpu_and_fits_the_gpu_or_is_refused() {
    let cells = Heightmap::MAX_CELLS;
    let planes = TerrainPlanes::from_heightmap(&Heightmap::flat(cells, 1.0, 0.0), 1);
    assert_eq!(planes.cells, bevy::math::UVec2::splat(cells));
    let g = grid(UVec3::splat(8));
    let one = [particle(Vec3::new(8192.3, 2.0, 8191.6), Vec3::ZERO)];
    let u = uniform(&ActiveParams::default(), &g, &planes, 1);
    let mut cpu = HeadlessSim::cpu(g, 1, &planes, u);
    cpu.add(&one);
    cpu.step(1500);
    let p = cpu.particles().expect("the CPU path")[0];
    assert!((p.position().y - 0.5).abs() < 0.02, "{:?}", p.position());
    let gp = gpu();
    let bytes = planes.heights.len() as u64 * 4;
    match HeadlessSim::gpu_on(gp.device.clone(), gp.queue.clone(), g, 1, &planes, u) {
        Ok(mut sim) => {
            assert!(bytes <= max_binding(&gp.device), "{bytes} bytes bound");
            sim.add(&one);
            sim.step(1500);
            assert!(sim.particles().expect("read back")[0].position().distance(p.position()) < 1e-4);
        }
        Err(HeadlessError::Sim(GpuSimError::BufferTooLarge { what, bytes: b, max })) => {
            assert_eq!((what, b), ("the terrain heights", bytes));
            assert!(b > max && max == max_binding(&gp.device));
        }
        Err(other) => panic!("{other}"),
    }
}

/// Kinetic plus gravitational energy (J): a dissipative step may only lose it.
fn energy(particles: &[Particle], gravity: f32) -> f64 {
    particles
        .iter()
        .filter(|p| p.is_alive())
        .map(|p| p.mass() as f64 * (0.5 * (p.velocity().length() as f64).powi(2) + gravity.abs() as f64 * p.position().y as f64))
        .sum()
}

/// A block dropped onto the ground under the spring stiffness at both ends of its range, with both
/// contact laws and the largest valid Δt asked (so the stability limit is what steps, where it
/// lies below): nothing
/// turns non-finite and the energy never exceeds its start by more than 0.1 % of the weight times
/// a particle radius. Beyond either end of the range the stiffness is refused.
#[test]
fn the_spring_at_its_range_ends_and_dt_at_its_stability_limit_stay_bounded() {
    let planes = flat(16);
    let g = grid(UVec3::splat(16));
    // 5 cm apart and 10 cm above the ground: no spring is loaded at the start, so the energy
    // counted (kinetic and gravitational) is all there is.
    let particles: Vec<Particle> =
        (0..27).map(|i| particle(Vec3::new(6.0, 0.6, 6.0) + Vec3::new((i % 3) as f32, (i / 9) as f32, (i / 3 % 3) as f32) * 1.05, Vec3::ZERO)).collect();
    let weight: f64 = particles.iter().map(|p| p.mass() as f64 * 9.81).sum();
    for model in [ContactModel::Paper, ContactModel::Granular] {
        for spring in [ranges::SPRING.min, ranges::SPRING.max] {
            let dem = DemParams { model, spring, attraction: 0.0, ..DemParams::default() };
            let terrain = TerrainContact { attraction: 0.0, ..TerrainContact::default() };
            let settings = SimSettings { dt: ranges::DT.max, ..SimSettings::default() };
            let active = ActiveParams { dem, terrain, settings, min_mass: particles[0].mass() };
            let dt = active.stable_dt();
            // The stiff end holds Δt at its limit; the soft end's limit may lie above the largest
            // valid Δt, which then steps.
            assert!(dt <= settings.dt && (spring < ranges::SPRING.max || dt < 1e-3), "{model:?}, k = {spring}: Δt {dt} s");
            // Half a second, or a thousand contact times of the stiffest spring.
            let steps = ((0.5 / dt) as u32).min(3000);
            let start = energy(&particles, 9.81);
            for sim in both(&planes, g, &active, &particles, steps) {
                let after = sim.particles().expect("read back");
                assert!(after.iter().all(|p| p.position().is_finite() && p.velocity().is_finite()), "{model:?}, k = {spring}");
                assert_eq!(sim.counters().expect("read back").removed_non_finite, 0);
                let end = energy(&after, 9.81);
                assert!(end <= start + 1e-3 * weight * 0.5, "{model:?}, k = {spring} N/m, Δt = {dt} s: {start} J -> {end} J");
            }
        }
    }
    for spring in [ranges::SPRING.min * 0.99, ranges::SPRING.max * 1.01] {
        let err = DemParams { spring, ..DemParams::default() }.validate().expect_err("outside the range");
        assert_eq!(err.field, "DemParams.spring");
    }
}
