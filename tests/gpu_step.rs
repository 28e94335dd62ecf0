//! A full GPU substep agrees with the CPU oracle.

use bevy::math::UVec3;
use bevy_avalanche::params::{ActiveParams, FrictionLaw, SnowPreset, TerrainContact};
use bevy_avalanche::sim::layout::Particle;
use bevy_avalanche::sim::spawn::{ReleaseZone, release_particles};
use bevy_avalanche::terrain::{Heightmap, TerrainPlanes};

use crate::common::{cpu_steps, gpu_steps, grid, uniform};

/// Matches each GPU particle to the nearest CPU one (live ones ≥ 0.9 m apart) and returns the
/// largest position difference.
fn max_position_error(gpu: &[Particle], cpu: &[Particle]) -> f32 {
    let mut cpu: Vec<Particle> = cpu.iter().copied().filter(Particle::is_alive).collect();
    cpu.sort_by(|a, b| a.pos_radius.x.total_cmp(&b.pos_radius.x));
    let live: Vec<&Particle> = gpu.iter().filter(|p| p.is_alive()).collect();
    assert_eq!(live.len(), cpu.len(), "live counts");
    let mut worst = 0.0f32;
    for p in live {
        let x = p.pos_radius.x;
        let start = cpu.partition_point(|q| q.pos_radius.x < x - 0.3);
        let best = cpu[start..].iter().take_while(|q| q.pos_radius.x <= x + 0.3).map(|q| q.position().distance(p.position())).fold(f32::INFINITY, f32::min);
        worst = worst.max(best);
    }
    worst
}

fn dense_flow(n_side: f32) -> (TerrainPlanes, Vec<Particle>) {
    let planes = TerrainPlanes::from_heightmap(&Heightmap::inclined(128, 1.0, 35f32.to_radians()), 1);
    let zone = ReleaseZone::rect(bevy::math::Vec2::new(40.0, 64.0), bevy::math::Vec2::splat(n_side), 2.0);
    let mut particles = release_particles(&zone, &planes, 0.5, u64::MAX).unwrap();
    for (i, p) in particles.iter_mut().enumerate() {
        p.vel_inv_mass.x = 2.0 + (i % 7) as f32 * 0.1;
    }
    (planes, particles)
}

#[test]
fn substeps_match_the_cpu_oracle() {
    let voellmy = SnowPreset {
        terrain: TerrainContact { friction_law: FrictionLaw::Voellmy, voellmy_xi: 500.0, earth_pressure: 1.0, ..SnowPreset::DRY_ICY.terrain },
        ..SnowPreset::DRY_ICY
    };
    let samosat = SnowPreset { terrain: TerrainContact { friction_law: FrictionLaw::SamosAt, ..SnowPreset::DRY_ICY.terrain }, ..SnowPreset::DRY_ICY };
    for (half, preset) in
        [(12.0, SnowPreset::PAPER), (12.0, SnowPreset::DRY_ICY), (12.0, voellmy), (12.0, samosat), (38.0, SnowPreset::PAPER), (38.0, SnowPreset::WET_SLUSHY)]
    {
        let (planes, particles) = dense_flow(half);
        assert!((1000..12_000).contains(&particles.len()), "{} particles", particles.len());
        let g = grid(UVec3::new(64, 32, 64));
        let a = ActiveParams::try_new(preset.dem, preset.terrain, Default::default(), 157.0).unwrap();
        let u = uniform(&a, &g, &planes, particles.len() as u32);
        let steps = 8;
        let (gpu, gpu_counters) = gpu_steps(g, &planes, &u, &particles, steps);
        let cpu = cpu_steps(g, &planes, &u, &particles, steps);
        let err = max_position_error(&gpu, &cpu.particles);
        assert!(err < 1e-4, "{} particles, {:?}, {:?}: max position error {err} m", particles.len(), preset.dem.model, preset.terrain.friction_law);
        assert_eq!(gpu_counters, cpu.counters);
        let moved = gpu.iter().zip(&particles).any(|(a, b)| a.position() != b.position());
        assert!(moved);
        if preset.terrain.earth_pressure > 0.0 && matches!(preset.terrain.friction_law, FrictionLaw::Voellmy | FrictionLaw::SamosAt) {
            // The earth pressure moved the flow by more than the paths differ.
            let without = ActiveParams::try_new(preset.dem, TerrainContact { earth_pressure: 0.0, ..preset.terrain }, Default::default(), 157.0).unwrap();
            let other = cpu_steps(g, &planes, &uniform(&without, &g, &planes, particles.len() as u32), &particles, steps);
            let shift = max_position_error(&other.particles, &cpu.particles);
            assert!(shift > 1e-3, "the earth pressure moved particles {shift} m");
        }
    }
}

#[test]
fn nan_particle_is_removed_and_counted_without_harming_neighbours() {
    let (planes, mut particles) = dense_flow(4.0);
    particles[10].vel_inv_mass.y = f32::NAN;
    let g = grid(UVec3::new(64, 32, 64));
    let u = uniform(&ActiveParams::default(), &g, &planes, particles.len() as u32);
    let (gpu, counters) = gpu_steps(g, &planes, &u, &particles, 4);
    assert_eq!(counters.removed_non_finite, 1);
    assert_eq!(gpu.iter().filter(|p| p.is_alive()).count(), particles.len() - 1);
    assert!(gpu.iter().filter(|p| p.is_alive()).all(|p| p.position().is_finite() && p.velocity().is_finite()));
    let cpu = cpu_steps(g, &planes, &u, &particles, 4);
    assert_eq!(cpu.counters.removed_non_finite, 1);
    assert!(max_position_error(&gpu, &cpu.particles) < 1e-4);
}

/// Bit-reproducible: the same dense release, run twice from scratch on the same adapter with the
/// same substeps (granular contacts with their history, Voellmy reading the flow depth field that
/// integer atomics accumulate), gives identical particles, bit for bit, on both paths.
#[test]
fn the_same_run_twice_gives_identical_particles() {
    let voellmy = TerrainContact { friction_law: FrictionLaw::Voellmy, ..SnowPreset::DRY_ICY.terrain };
    let a = ActiveParams::try_new(SnowPreset::DRY_ICY.dem, voellmy, Default::default(), 157.0).unwrap();
    let (planes, particles) = dense_flow(12.0);
    let g = grid(UVec3::new(64, 32, 64));
    let u = uniform(&a, &g, &planes, particles.len() as u32);
    let bits = |ps: &[Particle]| bytemuck::cast_slice::<Particle, u32>(ps).to_vec();
    let steps = 60;
    let (first, _) = gpu_steps(g, &planes, &u, &particles, steps);
    let (second, _) = gpu_steps(g, &planes, &u, &particles, steps);
    assert!(first.iter().zip(&particles).any(|(a, b)| a.position().distance(b.position()) > 0.5), "the snow flowed");
    assert!(bits(&first) == bits(&second), "the GPU path reproduces itself bit for bit");
    let (cpu_first, cpu_second) = (cpu_steps(g, &planes, &u, &particles, steps), cpu_steps(g, &planes, &u, &particles, steps));
    assert!(bits(&cpu_first.particles) == bits(&cpu_second.particles), "the CPU path reproduces itself bit for bit");
}

/// Tags follow their particles through the reorders: on both paths the particle tagged k after
/// 40 substeps is the same one (the same position), and, run in small steps, the one whose path
/// from its release position is continuous.
#[test]
fn tags_follow_their_particles_on_both_paths() {
    use bevy_avalanche::sim::headless::HeadlessSim;
    let (planes, particles) = dense_flow(12.0);
    let g = grid(UVec3::new(64, 32, 64));
    let a = ActiveParams::try_new(SnowPreset::DRY_ICY.dem, SnowPreset::DRY_ICY.terrain, Default::default(), 157.0).unwrap();
    let u = uniform(&a, &g, &planes, particles.len() as u32);
    let mut by_tag = Vec::new();
    for gpu in [false, true] {
        let mut sim =
            if gpu { HeadlessSim::gpu(g, particles.len() as u32, &planes, u).unwrap() } else { HeadlessSim::cpu(g, particles.len() as u32, &planes, u) };
        let half = particles.len() / 2;
        sim.add(&particles[..half]);
        sim.add(&particles[half..]);
        let mut last: Vec<bevy::math::Vec3> = particles.iter().map(Particle::position).collect();
        let mut largest_jump = 0.0f32;
        for _ in 0..10 {
            sim.step(4);
            let (now, tags) = (sim.particles().unwrap(), sim.tags().unwrap());
            let mut sorted_tags = tags.clone();
            sorted_tags.sort_unstable();
            assert!(sorted_tags.iter().copied().eq(0..particles.len() as u32), "the tags stay a permutation");
            for (p, &t) in now.iter().zip(&tags) {
                largest_jump = largest_jump.max(p.position().distance(last[t as usize]));
                last[t as usize] = p.position();
            }
        }
        // 4 substeps at a few m/s move a particle millimetres; a wrong tag would jump a spacing.
        assert!(largest_jump < 0.1, "gpu {gpu}: a tagged particle jumped {largest_jump} m in 4 substeps");
        by_tag.push(last);
    }
    let worst = by_tag[0].iter().zip(&by_tag[1]).map(|(a, b)| a.distance(*b)).fold(0.0, f32::max);
    assert!(worst < 1e-3, "the particle of each tag on the GPU is the CPU's: {worst} m apart");
}

/// The step staging its tiles' candidates in workgroup memory (as on hardware adapters) gives the
/// same particles and contact history, bit for bit, as the step reading them from storage (as on
/// lavapipe): it reads the same candidates in the same order. The scene has tiles of both kinds
/// (by the oracle's twin of the staging): the flow's, which stage all their candidates, and
/// those of a block packed with 27 small particles a cell, whose candidates overflow the staged
/// copy, so they stage the runs that fit and read the others from storage.
#[test]
fn a_staging_step_gives_the_bits_of_one_reading_storage() {
    use bevy::math::Vec3;
    use bevy_avalanche::compute::constants::STEP_TILE;
    use bevy_avalanche::sim::cpu::CpuSim;
    use bevy_avalanche::sim::cpu::staging::stage_tile;
    use bevy_avalanche::sim::gpu::kernels::Kernels;
    use bevy_avalanche::sim::headless::HeadlessSim;
    let voellmy = SnowPreset { terrain: TerrainContact { friction_law: FrictionLaw::Voellmy, ..SnowPreset::DRY_ICY.terrain }, ..SnowPreset::DRY_ICY };
    let (planes, mut particles) = dense_flow(12.0);
    let (r, spacing) = (0.16, 0.33);
    for i in 0..12u32.pow(3) {
        let at = Vec3::new(80.0, 34.0, 60.0) + Vec3::new((i % 12) as f32, (i / 12 % 12) as f32, (i / 144) as f32) * spacing;
        particles.push(Particle::new(at, Vec3::ZERO, r, 157.0 * (r / 0.5f32).powi(3)));
    }
    let g = grid(UVec3::new(64, 32, 64));
    let n = particles.len() as u32;
    let gpu = crate::common::gpu();
    let kernels = [false, true].map(|stages| Kernels::with_staging(&gpu.device, stages).unwrap());
    for preset in [SnowPreset::PAPER, voellmy] {
        let a = ActiveParams::try_new(preset.dem, preset.terrain, Default::default(), 157.0).unwrap();
        let u = uniform(&a, &g, &planes, n);
        let mut oracle = CpuSim::new(g, n);
        oracle.append(&particles);
        oracle.build_grid();
        let counts = oracle.gather_counts(&u);
        assert!(0 < counts.staged_candidates && counts.staged_candidates < counts.candidates, "tiles of both kinds: {counts:?}");
        let mut tiles = oracle.sorted().chunks(STEP_TILE as usize).map(|t| stage_tile(&oracle.sort_grid, &oracle.cell_start, t, &u));
        assert!(tiles.any(|t| t.slots > 0 && t.runs_left > 0), "tiles that stage part of their runs");
        let [plain, staged] = kernels.each_ref().map(|k| {
            let mut sim = HeadlessSim::gpu_with(gpu.device.clone(), gpu.queue.clone(), Some(k), g, n, &planes, u).unwrap();
            sim.add(&particles);
            sim.step(24);
            sim.state().unwrap()
        });
        let moved = plain.particles.iter().filter(|p| p.is_alive()).zip(&particles).filter(|(p, q)| p.position().distance(q.position()) > 0.01).count();
        assert!(moved > particles.len() / 2, "the snow moved: {moved}");
        assert!(bytemuck::cast_slice::<_, u32>(&plain.particles) == bytemuck::cast_slice::<_, u32>(&staged.particles), "particles, bit for bit");
        assert!(bytemuck::cast_slice::<_, u32>(&plain.history) == bytemuck::cast_slice::<_, u32>(&staged.history), "contact history, bit for bit");
    }
}
