//! The model against analytic expectations and conservation laws (CPU oracle; the GPU is held
//! to the oracle in gpu_step.rs).

use bevy::math::{UVec3, Vec3};
use bevy_avalanche::params::{ActiveParams, ContactModel, DemParams, FrictionLaw, SimSettings, SnowPreset, TerrainContact};
use bevy_avalanche::sim::layout::Particle;
use bevy_avalanche::terrain::{Heightmap, TerrainPlanes};

use crate::common::{Rng, block, cpu_steps, flat, grid, particle, uniform};

fn no_gravity() -> SimSettings {
    SimSettings { gravity: Vec3::ZERO, ..Default::default() }
}

fn active(dem: DemParams, terrain: TerrainContact, settings: SimSettings) -> ActiveParams {
    ActiveParams::try_new(dem, terrain, settings, 157.0).unwrap()
}

#[test]
fn pressed_spheres_separate_and_conserve_momentum() {
    let planes = flat(32);
    let g = grid(UVec3::splat(16));
    let a = active(DemParams { attraction: 0.0, ..Default::default() }, TerrainContact::default(), no_gravity());
    let ps = [particle(Vec3::new(10.0, 10.0, 10.0), Vec3::ZERO), particle(Vec3::new(10.8, 10.0, 10.0), Vec3::ZERO)];
    let u = uniform(&a, &g, &planes, 2);
    let cpu = cpu_steps(g, &planes, &u, &ps, 400);
    let (p, q) = (cpu.particles[0], cpu.particles[1]);
    assert!(p.position().distance(q.position()) > 1.0, "they separate");
    let momentum = p.velocity() * p.mass() + q.velocity() * q.mass();
    assert!(momentum.length() < 1e-2, "momentum {momentum}");
    let (left, right) = if p.position().x < q.position().x { (p, q) } else { (q, p) };
    assert!(left.velocity().x < 0.0 && right.velocity().x > 0.0);
}

#[test]
fn head_on_restitution_matches_the_spring_dashpot() {
    let planes = flat(64);
    let g = grid(UVec3::splat(32));
    let (k, mu, m) = (2.0e5f32, 1.7e3f32, 157.0f32);
    let m_eff = 0.5 * m;
    let zeta = mu / (2.0 * (k * m_eff).sqrt());
    let expected = (-zeta * std::f32::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
    let dem = DemParams { model: ContactModel::Paper, spring: k, damping: mu, shear: 300.0, attraction: 0.0, ..SnowPreset::PAPER.dem };
    let t_c = dem.contact_time(m);
    let settings = SimSettings { gravity: Vec3::ZERO, dt: t_c / 200.0, max_substeps_per_frame: 10_000 };
    let a = active(dem, TerrainContact::default(), settings);
    let v0 = 1.5;
    let ps = [Particle::new(Vec3::new(20.0, 20.0, 20.0), Vec3::X * v0, 0.5, m), Particle::new(Vec3::new(21.05, 20.0, 20.0), -Vec3::X * v0, 0.5, m)];
    let u = uniform(&a, &g, &planes, 2);
    let cpu = cpu_steps(g, &planes, &u, &ps, 600);
    let (p, q) = (cpu.particles[0], cpu.particles[1]);
    assert!(p.position().distance(q.position()) > 1.0, "contact is over");
    let e = (p.velocity() - q.velocity()).length() / (2.0 * v0);
    assert!((e - expected).abs() < 0.02 * expected, "restitution {e}, analytic {expected}");
}

#[test]
fn particle_at_rest_on_flat_ground_stays_put() {
    let planes = flat(32);
    let g = grid(UVec3::splat(16));
    let a = ActiveParams::default();
    let start = Vec3::new(16.3, 0.5, 16.7);
    let u = uniform(&a, &g, &planes, 1);
    let cpu = cpu_steps(g, &planes, &u, &[particle(start, Vec3::ZERO)], 2000);
    let p = cpu.particles[0];
    let r = p.radius();
    assert!(p.position().y > 0.99 * r && p.position().y < 1.005 * r, "height {}", p.position().y);
    let drift = (p.position() - start).with_y(0.0).length();
    assert!(drift < 1e-5, "drift {drift} m");
}

fn incline(angle_deg: f32) -> TerrainPlanes {
    TerrainPlanes::from_heightmap(&Heightmap::inclined(128, 1.0, angle_deg.to_radians()), 1)
}

/// A single particle released at rest on a 128 m incline falling along +x.
fn slide(angle_deg: f32, terrain: TerrainContact, seconds: f32) -> (Particle, f32) {
    let planes = incline(angle_deg);
    let g = grid(UVec3::splat(64));
    let a = active(DemParams::default(), terrain, SimSettings::default());
    let x = 10.0;
    let h = planes.height_at(x, 64.0).unwrap();
    let n = planes.plane_at(x, 64.0).unwrap().truncate();
    let start = Vec3::new(x, h, 64.0) + n * 0.5;
    let u = uniform(&a, &g, &planes, 1);
    let steps = (seconds / u.dt).round() as u32;
    let p = cpu_steps(g, &planes, &u, &[particle(start, Vec3::ZERO)], steps).particles[0];
    (p, (p.position() - start).length())
}

#[test]
fn particle_on_a_steep_slope_slides_down() {
    let (p, dist) = slide(40.0, TerrainContact::default(), 2.0);
    assert!(p.is_alive() && p.velocity().x > 1.0 && p.velocity().y < 0.0, "velocity {}", p.velocity());
    let frictionless = 0.5 * 9.81 * 40f32.to_radians().sin() * 4.0;
    assert!(dist > 0.5 * frictionless && dist < frictionless * 1.01, "slid {dist} m of {frictionless}");
}

#[test]
fn coulomb_block_accelerates_at_g_sin_minus_mu_cos() {
    let mu = 0.3;
    let terrain = TerrainContact { friction_law: FrictionLaw::Coulomb, coulomb_mu: mu, restitution: 0.0, attraction: 0.0, ..Default::default() };
    let (theta, t) = (35f32.to_radians(), 2.0);
    let (_, dist) = slide(35.0, terrain, t);
    let expected = 0.5 * 9.81 * (theta.sin() - mu * theta.cos()) * t * t;
    assert!((dist - expected).abs() < 0.03 * expected, "slid {dist} m, analytic {expected} m");
    // Below the friction angle it sticks.
    let (_, dist) = slide(12.0, terrain, 1.0);
    assert!(dist < 0.01, "moved {dist} m on a slope below the friction angle");
}

/// Horizontal RMS radius of the live particles about their centroid.
fn spread(ps: &[Particle]) -> f32 {
    let live: Vec<Vec3> = ps.iter().filter(|p| p.is_alive()).map(|p| p.position().with_y(0.0)).collect();
    let c = live.iter().copied().sum::<Vec3>() / live.len() as f32;
    (live.iter().map(|p| p.distance_squared(c)).sum::<f32>() / live.len() as f32).sqrt()
}

#[test]
fn attraction_holds_a_lump_that_spreads_without_it() {
    let planes = flat(64);
    let g = grid(UVec3::splat(32));
    let lump = block(Vec3::new(30.0, 0.51, 30.0), 4, 6, 4, &mut Rng(3));
    let terrain = TerrainContact { friction_law: FrictionLaw::Viscous, friction: 0.0, restitution: 0.0, attraction: 0.0, ..Default::default() };
    let run = |beta: f32| {
        let dem = DemParams { model: ContactModel::Paper, spring: 5.0e4, damping: 2.0e3, shear: 0.0, attraction: beta, ..SnowPreset::PAPER.dem };
        let a = active(dem, terrain, SimSettings::default());
        let u = uniform(&a, &g, &planes, lump.len() as u32);
        let steps = (4.0 / u.dt) as u32;
        spread(&cpu_steps(g, &planes, &u, &lump, steps).particles)
    };
    let initial = spread(&lump);
    let loose = run(0.0);
    let sticky = run(8.0e3);
    assert!(loose > 1.5 * initial, "without attraction the lump spreads: {initial} -> {loose}");
    assert!(sticky < 1.15 * initial, "attraction holds it: {initial} -> {sticky}");
}

#[test]
fn particles_leaving_the_terrain_are_removed_and_counted() {
    let planes = incline(30.0);
    let g = grid(UVec3::splat(64));
    let mut rng = Rng(5);
    let start: Vec<Particle> = (0..300)
        .map(|i| {
            let x = 100.0 + (i % 10) as f32 * 1.1;
            let z = 40.0 + (i / 10) as f32 * 1.1;
            let y = planes.height_at(x, z).unwrap() + 0.6 + rng.range(0.0, 0.01);
            particle(Vec3::new(x, y, z), Vec3::new(12.0, 0.0, 0.0))
        })
        .collect();
    let u = uniform(&ActiveParams::default(), &g, &planes, start.len() as u32);
    let cpu = cpu_steps(g, &planes, &u, &start, 1500);
    let live = cpu.particles.iter().filter(|p| p.is_alive()).count() as u32;
    assert!(cpu.counters.removed_outside > 250, "most flow off the low edge: {}", cpu.counters.removed_outside);
    assert_eq!(live + cpu.counters.removed_outside + cpu.counters.removed_non_finite, 300, "every particle is accounted for");
    assert_eq!(cpu.particles.len(), 300, "slots are kept");
}
