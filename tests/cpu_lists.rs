//! The CPU path's Verlet neighbour lists change its loop, not its results: substeps with the
//! lists equal those gathering from the 27 cells, bit for bit, for every law; so do those that
//! evaluate each pair's force once for both particles, and those that keep each list's order
//! from substep to substep where no particle of it changed cells; so do the pair pass's four
//! contacts at a time in SIMD lanes.

use bevy::math::{UVec3, Vec2, Vec3, Vec3A};
use bevy_avalanche::params::{ActiveParams, FrictionLaw, SnowPreset, TerrainContact};
use bevy_avalanche::sim::cpu::{CpuSim, contact_force, lanes};
use bevy_avalanche::sim::headless::HeadlessSim;
use bevy_avalanche::sim::layout::{Particle, SimUniform};
use bevy_avalanche::sim::spawn::{ReleaseZone, release_particles};
use bevy_avalanche::terrain::{Heightmap, TerrainPlanes};
use proptest::prelude::*;

use crate::common::{grid, uniform};

/// A dense release on a 35° incline of 128 m, wider than the 64-cell grid, so the grid wraps
/// under it on every axis; every seventh particle faster, so neighbours part and lists rebuild.
fn flow() -> (TerrainPlanes, Vec<Particle>) {
    let planes = TerrainPlanes::from_heightmap(&Heightmap::inclined(128, 1.0, 35f32.to_radians()), 1);
    let zone = ReleaseZone::rect(Vec2::new(60.0, 64.0), Vec2::splat(10.0), 2.0);
    let mut particles = release_particles(&zone, &planes, 0.5, u64::MAX).unwrap();
    for (i, p) in particles.iter_mut().enumerate() {
        p.vel_inv_mass.x = 2.0 + (i % 7) as f32 * 0.3;
    }
    (planes, particles)
}

fn run(planes: &TerrainPlanes, u: SimUniform, particles: &[Particle], lists: bool, steps: u32) -> CpuSim {
    let g = grid(UVec3::new(64, 32, 64));
    let mut sim = HeadlessSim::cpu(g, particles.len() as u32, planes, u);
    sim.cpu_sim().expect("the CPU path").lists.enabled = lists;
    sim.add(particles);
    sim.step(steps);
    sim.into_cpu_sim().expect("the CPU path")
}

#[test]
fn substeps_with_neighbour_lists_equal_the_cell_gather_bit_for_bit() {
    let voellmy = TerrainContact { friction_law: FrictionLaw::Voellmy, voellmy_xi: 500.0, ..SnowPreset::DRY_ICY.terrain };
    let samosat = TerrainContact { friction_law: FrictionLaw::SamosAt, ..SnowPreset::DRY_ICY.terrain };
    let paper_voellmy = TerrainContact { friction_law: FrictionLaw::Voellmy, ..SnowPreset::PAPER.terrain };
    let cases = [
        ("paper", SnowPreset::PAPER.dem, SnowPreset::PAPER.terrain),
        ("paper, Voellmy", SnowPreset::PAPER.dem, paper_voellmy),
        ("dry", SnowPreset::DRY_ICY.dem, SnowPreset::DRY_ICY.terrain),
        ("dry, Voellmy", SnowPreset::DRY_ICY.dem, voellmy),
        ("dry, samosAT", SnowPreset::DRY_ICY.dem, samosat),
        ("wet", SnowPreset::WET_SLUSHY.dem, SnowPreset::WET_SLUSHY.terrain),
    ];
    let (planes, mut particles) = flow();
    // One particle goes non-finite: its removal must drop the lists that name it.
    particles[100].vel_inv_mass.y = f32::NAN;
    let bits = |ps: &[Particle]| bytemuck::cast_slice::<Particle, u32>(ps).to_vec();
    let steps = 80;
    for (name, dem, terrain) in cases {
        let a = ActiveParams::try_new(dem, terrain, Default::default(), 157.0).unwrap();
        let g = grid(UVec3::new(64, 32, 64));
        let u = uniform(&a, &g, &planes, particles.len() as u32);
        let (listed, cells) = (run(&planes, u, &particles, true, steps), run(&planes, u, &particles, false, steps));
        assert!(listed.particles.iter().zip(&particles).any(|(a, b)| a.position().distance(b.position()) > 1.0), "{name}: the snow flowed");
        assert!(bits(&listed.particles) == bits(&cells.particles), "{name}: the particles equal the cell gather's bit for bit");
        let history = |s: &CpuSim| bytemuck::cast_slice::<_, u32>(&s.history).to_vec();
        assert!(history(&listed) == history(&cells), "{name}: spins, rest times and contact history equal the cell gather's");
        assert_eq!(listed.tags, cells.tags, "{name}: tags");
        assert_eq!(listed.counters, cells.counters, "{name}: counters");
        assert_eq!(listed.counters.removed_non_finite, 1, "{name}: the NaN particle was removed");
        // Kept across substeps, and rebuilt as the flow moved on.
        let builds = listed.lists.builds;
        assert!((3..steps as u64 / 2).contains(&builds), "{name}: {builds} builds in {steps} substeps");
        assert_eq!(cells.lists.builds, 0, "{name}: no lists when turned off");
        // Each build orders every list; between builds only the particles whose neighbourhood
        // changed cells are ordered anew, and the rest keep their order.
        let (taken, n) = (listed.lists.orders_taken, particles.len() as u64);
        assert!(taken > builds * (n - 1) && taken < steps as u64 * n / 4, "{name}: {taken} orders taken, {builds} builds of {n} lists");
        // Each pair once with either law: every substep but those whose lists a removal had
        // dropped.
        let pairs = listed.lists.pair_substeps;
        assert!(pairs > steps as u64 / 2, "{name}: {pairs} of {steps} substeps evaluated each pair once");
    }
}

/// A particle near the origin; some pairs of them touch, some do not, some coincide.
fn near_particle() -> impl Strategy<Value = Particle> {
    let coordinate = prop_oneof![1 => Just(0.0f32), 8 => -0.8f32..0.8];
    let velocity = prop_oneof![1 => Just(0.0f32), 16 => -20.0f32..20.0, 1 => Just(f32::NAN), 1 => Just(f32::INFINITY)];
    ([coordinate.clone(), coordinate.clone(), coordinate], [velocity.clone(), velocity.clone(), velocity], 0.05f32..0.6, 10.0f32..200.0)
        .prop_map(|(p, v, r, m)| Particle::new(Vec3::from_array(p), Vec3::from_array(v), r, m))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]
    /// Four pairs in SIMD lanes give each pair's force bit for bit as one at a time, touching
    /// or not, coincident, with velocities that are not finite, under two presets' constants.
    #[test]
    fn four_contacts_in_lanes_equal_one_at_a_time_bit_for_bit(
        pairs in prop::array::uniform4((near_particle(), near_particle())),
        wet in any::<bool>(),
    ) {
        let dem = if wet { SnowPreset::WET_SLUSHY.dem } else { SnowPreset::PAPER.dem };
        let a = ActiveParams::try_new(dem, SnowPreset::PAPER.terrain, Default::default(), 157.0).unwrap();
        let planes = TerrainPlanes::from_heightmap(&Heightmap::inclined(8, 1.0, 0.3), 1);
        let u = uniform(&a, &grid(UVec3::new(8, 8, 8)), &planes, 8);
        let one = |(p, q): &(Particle, Particle)| contact_force(&u, Vec3A::from_vec4(p.pos_radius), Vec3A::from_vec4(p.vel_inv_mass), p.radius(), q);
        let four = lanes::contact_forces(&u, pairs.each_ref().map(|(p, _)| p), pairs.each_ref().map(|(_, q)| q));
        // NaN for NaN: Rust leaves a NaN's sign and payload unspecified.
        let bits = |f: Vec3A| f.to_array().map(|c| if c.is_nan() { f32::NAN.to_bits() } else { c.to_bits() });
        for (pair, lane) in pairs.iter().zip(four) {
            prop_assert_eq!(bits(lane), bits(one(pair)), "{:?}", pair);
        }
    }
}
