//! The granular contact law: the contact against its definition, the pair restitution against the
//! clamped spring–dashpot's analytic value, sticking and sliding, piles that come to rest with a
//! measured angle of repose, and the GPU path against the CPU oracle.

use bevy::math::{UVec3, Vec3, Vec3A};
use bevy_avalanche::params::{ActiveParams, ContactModel, DemParams, FrictionLaw, SimSettings, SnowPreset, TerrainContact, clamped_restitution};
use bevy_avalanche::sim::cpu::{CpuSim, RollingSums, granular_force, spin_response};
use bevy_avalanche::sim::grid::SimGrid;
use bevy_avalanche::sim::layout::{ContactSlot, Particle, ParticleHistory, SimUniform};
use bevy_avalanche::terrain::{Heightmap, TerrainPlanes};

use crate::common::{Rng, cpu_steps, flat, gpu, grid, headless, particle, uniform};

/// The granular law with the dry preset's spring, a chosen μ_p, and Coulomb terrain friction.
fn granular(friction: f32, terrain_mu: f32) -> ActiveParams {
    let dem = DemParams { friction, ..SnowPreset::DRY_ICY.dem };
    let terrain = TerrainContact { friction_law: FrictionLaw::Coulomb, coulomb_mu: terrain_mu, attraction: 0.0, ..SnowPreset::DRY_ICY.terrain };
    ActiveParams::try_new(dem, terrain, SimSettings::default(), 157.0).unwrap()
}

/// A non-spinning contact of a particle of radius 0.5 m: (force, new ξ).
fn contact(u: &SimUniform, pa: Vec3A, va: Vec3A, inv_m: f32, b: &Particle, xi: impl FnOnce() -> Vec3A) -> (Vec3A, Vec3A) {
    let c = granular_force(u, pa, va, Vec3A::ZERO, 0.5, inv_m, b, Vec3A::ZERO, xi).expect("touching");
    (c.force, c.xi)
}

#[test]
fn contact_sticks_below_the_coulomb_limit_and_slides_at_it() {
    let a = granular(0.5, 0.3);
    let u = uniform(&a, &grid(UVec3::splat(16)), &flat(16), 2);
    let b = particle(Vec3::ZERO, Vec3::ZERO);
    let (k, k_t) = (u.spring, u.tangential_ratio * u.spring);
    let inv_m = b.vel_inv_mass.w;
    let eta_n = 2.0 * u.damping_ratio * (u.spring / (2.0 * inv_m)).sqrt();
    // Resting overlap of 1 cm along +y, no relative motion: F_n = k·δ, no tangential force.
    let pa = Vec3A::new(0.0, 0.99, 0.0);
    let (f, xi) = contact(&u, pa, Vec3A::ZERO, inv_m, &b, || Vec3A::ZERO);
    assert!((f - Vec3A::Y * k * 0.01).length() < 1e-3 * k * 0.01, "normal force {f}");
    assert_eq!(xi, Vec3A::ZERO);
    // A small remembered displacement sticks: F_t = −k_t·ξ, ξ kept.
    let xi0 = Vec3A::new(1e-4, 0.0, 0.0);
    let (f, xi) = contact(&u, pa, Vec3A::ZERO, inv_m, &b, || xi0);
    assert!((f.x + k_t * 1e-4).abs() < 1e-3 * k_t * 1e-4, "sticking force {f}");
    assert!((xi - xi0).length() < 1e-9);
    // Sliding at v_t = 0.2 m/s with a large displacement: |F_t| = μ_p·F_n and ξ is cut back so
    // that −k_t·ξ − η_t·v_t equals the capped force.
    let vt = Vec3A::new(0.0, 0.0, 0.2);
    let (f, xi) = contact(&u, pa, vt, inv_m, &b, || Vec3A::new(0.0, 0.0, 0.05));
    let f_n = k * 0.01;
    let f_t = f - Vec3A::Y * f.y;
    assert!((f.y - f_n).abs() < 1e-3 * f_n);
    assert!((f_t.length() - 0.5 * f_n).abs() < 1e-3 * f_n, "capped {} of {}", f_t.length(), 0.5 * f_n);
    assert!(f_t.z < 0.0, "opposes the sliding");
    let rebuilt = -k_t * xi - 0.5 * eta_n * vt;
    assert!((rebuilt - f_t).length() < 1e-3 * f_n, "ξ matches the cap: {rebuilt} vs {f_t}");
    // A remembered displacement out of the tangent plane is turned into it, keeping its length.
    let (_, xi) = contact(&u, pa, Vec3A::ZERO, inv_m, &b, || Vec3A::new(3e-5, 4e-5, 0.0));
    assert!(xi.y.abs() < 1e-9 && (xi.length() - 5e-5).abs() < 1e-9, "turned ξ {xi}");
    // Separating fast: the dashpot would pull; the normal force is clamped at zero.
    let (f, _) = contact(&u, pa, Vec3A::Y * 5.0, inv_m, &b, || Vec3A::ZERO);
    assert!(f.y.abs() < 1e-6, "no pull: {f}");
    assert!(granular_force(&u, Vec3A::new(0.0, 1.01, 0.0), Vec3A::ZERO, Vec3A::ZERO, 0.5, inv_m, &b, Vec3A::ZERO, || Vec3A::ZERO).is_none());
}

#[test]
fn a_rolling_contact_has_no_friction_and_a_slipping_one_turns_the_particle() {
    let u = uniform(&granular(0.5, 0.3), &grid(UVec3::splat(16)), &flat(16), 2);
    let b = particle(Vec3::ZERO, Vec3::ZERO);
    let inv_m = b.vel_inv_mass.w;
    let pa = Vec3A::new(0.0, 0.99, 0.0);
    let va = Vec3A::new(0.3, 0.0, 0.0);
    let tangential = |f: Vec3A| f - Vec3A::Y * f.y;
    let touch = |va: Vec3A, wa: Vec3A, wb: Vec3A| granular_force(&u, pa, va, wa, 0.5, inv_m, &b, wb, || Vec3A::ZERO).unwrap();
    // Rolling without slip over a still partner (v = ω × r): the contact point is at rest.
    let rolling = Vec3A::new(0.0, 0.0, -0.3 / 0.5);
    let c = touch(va, rolling, Vec3A::ZERO);
    assert!(c.xi.length() < 1e-9 && tangential(c.force).length() < 1e-3, "rolling: ξ {} F_t {}", c.xi, c.force);
    // Slipping without spin: friction opposes the slip, and its torque r·|F_t| turns the
    // particle towards rolling.
    let c = touch(va, Vec3A::ZERO, Vec3A::ZERO);
    let f_t = tangential(c.force);
    assert!(f_t.x < 0.0 && f_t.length() > 1.0, "friction {f_t}");
    assert!((c.torque(0.5).length() - 0.5 * f_t.length()).abs() < 1e-4 * f_t.length(), "torque {}", c.torque(0.5));
    assert!(c.torque(0.5).dot(rolling) > 0.0, "the torque spins the particle the rolling way");
    assert!((c.normal - u.spring * 0.01).abs() < 1e-3 * c.normal);
    // A still particle on a partner whose surface turns under it towards −x is dragged along.
    let c = touch(Vec3A::ZERO, Vec3A::ZERO, Vec3A::Z * 2.0);
    assert!(tangential(c.force).x < -1.0, "dragged by the partner's spin: {}", c.force);
}

#[test]
fn rolling_resistance_holds_torques_within_its_budget_and_brakes_beyond_it() {
    let a = granular(0.5, 0.3);
    let u = uniform(&a, &grid(UVec3::splat(16)), &flat(16), 2);
    let (m, r) = (157.0f32, 0.5f32);
    let inertia = 0.4 * m * r * r;
    let mut sums = RollingSums::default();
    sums.add(&u, 1000.0, Vec3A::ZERO, r, r);
    let budget = a.dem.rolling_friction * 0.25 * 1000.0;
    assert!((sums.budget - budget).abs() < 1e-3);
    // Within the budget the particle does not roll at all (no creep).
    assert_eq!(spin_response(&u, Vec3A::ZERO, Vec3A::Z * 0.9 * budget, &sums, 1.0 / m, r), Vec3A::ZERO);
    // Beyond it the excess torque spins it up: Δω = (T − budget)·Δt/I.
    let w = spin_response(&u, Vec3A::ZERO, Vec3A::Z * 3.0 * budget, &sums, 1.0 / m, r);
    assert!((w.z - 2.0 * budget * u.dt / inertia).abs() < 1e-3 * w.z, "Δω {w}");
    // A spin is braked by at most budget·Δt/I per substep.
    let w = spin_response(&u, Vec3A::X * 3.0, Vec3A::ZERO, &sums, 1.0 / m, r);
    assert!((w.x - (3.0 - budget * u.dt / inertia)).abs() < 1e-4, "braked to {w}");
    // Two touching particles spinning against each other meet at their mean (0), not swap.
    let mut against = RollingSums::default();
    against.add(&u, 1e6, -Vec3A::X * 0.01, r, r);
    assert_eq!(spin_response(&u, Vec3A::X * 0.01, Vec3A::ZERO, &against, 1.0 / m, r), Vec3A::ZERO);
    // Relative to partners turning with it, nothing resists: a rigid cluster is not braked.
    let mut turning = RollingSums::default();
    turning.add(&u, 1000.0, Vec3A::X * 3.0, r, r);
    assert_eq!(spin_response(&u, Vec3A::X * 3.0, Vec3A::ZERO, &turning, 1.0 / m, r), Vec3A::X * 3.0);
    // In flight nothing resists either.
    assert_eq!(spin_response(&u, Vec3A::X * 3.0, Vec3A::ZERO, &RollingSums::default(), 1.0 / m, r), Vec3A::X * 3.0);
}

#[test]
fn a_glancing_collision_spins_both_and_conserves_angular_momentum() {
    let planes = flat(64);
    let g = grid(UVec3::splat(32));
    let ps = [particle(Vec3::new(20.0, 20.3, 20.0), Vec3::X * 2.0), particle(Vec3::new(21.2, 20.0, 20.0), -Vec3::X * 2.0)];
    let angular_momentum = |sim: &CpuSim| {
        let c = sim.particles.iter().map(|p| p.position()).sum::<Vec3>() / 2.0;
        let orbital: Vec3 = sim.particles.iter().map(|p| (p.position() - c).cross(p.velocity()) * p.mass()).sum();
        let spin: Vec3 = sim.particles.iter().zip(&sim.history).map(|(p, h)| Vec3::from_array(h.spin) * 0.4 * p.mass() * p.radius().powi(2)).sum();
        (orbital, spin)
    };
    for rolling_friction in [0.0f32, 1.0] {
        let dem = DemParams { friction: 0.5, rolling_friction, ..SnowPreset::DRY_ICY.dem };
        let settings = SimSettings { gravity: Vec3::ZERO, ..Default::default() };
        let a = ActiveParams::try_new(dem, TerrainContact::default(), settings, 157.0).unwrap();
        let u = uniform(&a, &g, &planes, 2);
        let mut cpu = CpuSim::new(g, 2);
        cpu.append(&ps);
        let (before, _) = angular_momentum(&cpu);
        for _ in 0..(1.0 / u.dt) as u32 {
            cpu.step(&u, &planes);
        }
        assert!(cpu.particles[0].position().distance(cpu.particles[1].position()) > 1.0, "contact is over");
        let (orbital, spin) = angular_momentum(&cpu);
        if rolling_friction == 0.0 {
            assert!(spin.length() > 0.05 * before.length(), "friction spins them: {spin} of {before}");
            let error = (orbital + spin - before).length();
            assert!(error < 0.02 * before.length(), "L {} → {} + {}", before, orbital, spin);
        } else {
            // μ_r ≥ 2·μ_p resists any torque a contact can exert: the particles never turn.
            assert_eq!(spin, Vec3::ZERO);
        }
    }
}

/// The GPU step writes only the id of an entry it leaves empty, so a contact that has ended leaves
/// its last ξ in the buffer. A state read back zeroes it and reads as the CPU path's: after a
/// glancing collision every entry is empty with ξ zero on both paths, though the GPU's buffer
/// still holds a ξ.
#[test]
fn a_state_read_back_holds_no_displacement_of_an_ended_contact() {
    let planes = flat(64);
    let g = grid(UVec3::splat(32));
    let ps = [particle(Vec3::new(20.0, 20.3, 20.0), Vec3::X * 2.0), particle(Vec3::new(21.2, 20.0, 20.0), -Vec3::X * 2.0)];
    let dem = DemParams { friction: 0.5, ..SnowPreset::DRY_ICY.dem };
    let settings = SimSettings { gravity: Vec3::ZERO, ..Default::default() };
    let u = uniform(&ActiveParams::try_new(dem, TerrainContact::default(), settings, 157.0).unwrap(), &g, &planes, 2);
    let entries = |h: &[ParticleHistory]| h.iter().flat_map(|h| h.contacts).collect::<Vec<ContactSlot>>();
    for on_gpu in [false, true] {
        let mut sim = headless(on_gpu, g, 2, &planes, u);
        sim.add(&ps);
        sim.step((1.0 / u.dt) as u32);
        let state = sim.state().unwrap();
        assert!(state.particles[0].position().distance(state.particles[1].position()) > 1.0, "contact is over");
        assert!(entries(&state.history).iter().all(|e| e.partner == 0 && e.xi == [0.0; 3]), "gpu {on_gpu}: {:?}", state.history);
        if let Some((gpu_sim, device, queue)) = sim.gpu_sim() {
            let raw = gpu_sim.read_history(device, queue, 2).unwrap();
            assert!(entries(&raw).iter().any(|e| e.partner == 0 && e.xi != [0.0; 3]), "the buffer keeps the ended contact's ξ");
        }
    }
}

#[test]
fn pair_restitution_matches_the_clamped_dashpot() {
    let planes = flat(64);
    let g = grid(UVec3::splat(32));
    for e in [0.1f32, 0.3, 0.5, 0.9] {
        let dem = DemParams { restitution: e, friction: 0.0, attraction: 0.0, ..SnowPreset::DRY_ICY.dem };
        let t_c = dem.contact_time(157.0);
        let settings = SimSettings { gravity: Vec3::ZERO, dt: t_c / 200.0, max_substeps_per_frame: 10_000 };
        let a = ActiveParams::try_new(dem, TerrainContact::default(), settings, 157.0).unwrap();
        assert!((clamped_restitution(dem.damping_ratio() as f64) - e as f64).abs() < 1e-5);
        let v0 = 1.5;
        let ps = [particle(Vec3::new(20.0, 20.0, 20.0), Vec3::X * v0), particle(Vec3::new(21.05, 20.0, 20.0), -Vec3::X * v0)];
        let u = uniform(&a, &g, &planes, 2);
        let cpu = cpu_steps(g, &planes, &u, &ps, 800);
        let (p, q) = (cpu.particles[0], cpu.particles[1]);
        assert!(p.position().distance(q.position()) > 1.0, "contact is over");
        let measured = (p.velocity() - q.velocity()).length() / (2.0 * v0);
        assert!((measured - e).abs() < 0.02 * e + 1e-3, "restitution {measured}, asked {e}");
    }
}

#[test]
fn paper_and_granular_laws_conserve_momentum() {
    let planes = flat(64);
    let g = grid(UVec3::splat(32));
    let mut rng = Rng(11);
    // Sparse enough that no particle has more contacts than it remembers (beyond them, the law
    // is no longer pairwise symmetric).
    let cloud: Vec<Particle> =
        (0..300).map(|_| particle(rng.vec3(Vec3::splat(20.0), Vec3::splat(30.0)), rng.vec3(Vec3::splat(-2.0), Vec3::splat(2.0)))).collect();
    let momentum = |ps: &[Particle]| ps.iter().map(|p| p.velocity().as_dvec3() * p.mass() as f64).sum::<bevy::math::DVec3>();
    for model in [ContactModel::Paper, ContactModel::Granular] {
        let dem = DemParams { model, attraction: 100.0, ..SnowPreset::DRY_ICY.dem };
        let settings = SimSettings { gravity: Vec3::ZERO, ..Default::default() };
        let a = ActiveParams::try_new(dem, TerrainContact::default(), settings, 157.0).unwrap();
        let u = uniform(&a, &g, &planes, cloud.len() as u32);
        let cpu = cpu_steps(g, &planes, &u, &cloud, 300);
        let drift = (momentum(&cpu.particles) - momentum(&cloud)).length();
        assert!(drift < 1e-3 * momentum(&cloud).length().max(157.0), "{model:?}: momentum drift {drift} kg·m/s");
    }
}

/// A face-centred cubic block of `cells`³ unit cells of 0.5 m particles, 0.2 % overlapping: every
/// interior particle touches 12 others, more than a particle has slots, with velocities of up to
/// ±`speed` m/s and random spins in its history.
fn fcc_block(cells: u32, speed: f32, rng: &mut Rng) -> (Vec<Particle>, Vec<[f32; 3]>) {
    let a = 0.998 * std::f32::consts::SQRT_2;
    let basis = [Vec3::ZERO, Vec3::new(0.5, 0.5, 0.0), Vec3::new(0.5, 0.0, 0.5), Vec3::new(0.0, 0.5, 0.5)];
    let mut ps = Vec::new();
    for (x, y, z) in (0..cells).flat_map(|x| (0..cells).flat_map(move |y| (0..cells).map(move |z| (x, y, z)))) {
        for b in basis {
            let at = Vec3::splat(12.0) + (Vec3::new(x as f32, y as f32, z as f32) + b) * a;
            ps.push(particle(at, rng.vec3(Vec3::splat(-speed), Vec3::splat(speed))));
        }
    }
    let spins = ps.iter().map(|_| rng.vec3(Vec3::splat(-2.0), Vec3::splat(2.0)).to_array()).collect();
    (ps, spins)
}

#[test]
fn contacts_of_a_dense_packing_obey_newtons_third_law() {
    // Each contact is remembered once, by its owner, so its two sides carry the same ξ and exert
    // equal and opposite forces however many contacts a particle has: the block's momentum
    // does not drift while it shears, sticks and slides (without gravity, ground or cohesion).
    let planes = flat(64);
    let g = grid(UVec3::splat(32));
    let (block, spins) = fcc_block(4, 0.3, &mut Rng(5));
    let dem = DemParams { model: ContactModel::Granular, attraction: 0.0, friction: 0.5, rolling_friction: 0.1, ..SnowPreset::DRY_ICY.dem };
    let settings = SimSettings { gravity: Vec3::ZERO, ..Default::default() };
    let a = ActiveParams::try_new(dem, TerrainContact::default(), settings, 157.0).unwrap();
    let u = uniform(&a, &g, &planes, block.len() as u32);
    let mut cpu = CpuSim::new(g, block.len() as u32);
    cpu.append(&block);
    cpu.step(&u, &planes);
    for (h, spin) in cpu.history.iter_mut().zip(&spins) {
        h.spin = *spin;
    }
    let momentum = |ps: &[Particle]| ps.iter().map(|p| p.velocity().as_dvec3() * p.mass() as f64).sum::<bevy::math::DVec3>();
    let start = momentum(&cpu.particles);
    let scale: f64 = cpu.particles.iter().map(|p| p.velocity().length() as f64 * p.mass() as f64).sum();
    let packed = block.iter().filter(|p| block.iter().filter(|q| p.position().distance(q.position()) < 1.0).count() == 13).count();
    assert!(packed > 20, "{packed} particles touch 12 others");
    let mut displaced = 0;
    for _ in 0..200 {
        cpu.step(&u, &planes);
        displaced = displaced.max(cpu.history.iter().flat_map(|h| &h.contacts).filter(|c| c.partner != 0 && Vec3::from_array(c.xi).length() > 1e-5).count());
    }
    assert!(displaced > block.len(), "the contacts shear: {displaced} displaced");
    let drift = (momentum(&cpu.particles) - start).length();
    assert!(drift < 1e-5 * scale, "momentum drift {drift} kg·m/s of Σ|p| {scale}");
}

/// Greatest speed of the live particles (m/s).
fn max_speed(ps: &[Particle]) -> f32 {
    ps.iter().filter(|p| p.is_alive()).map(|p| p.velocity().length()).fold(0.0, f32::max)
}

/// A 4 × 4 × 3 block of simple-cubic particles resting on a 128 m incline of `angle_deg`.
fn block_on_incline(angle_deg: f32) -> (TerrainPlanes, Vec<Particle>) {
    let planes = TerrainPlanes::from_heightmap(&Heightmap::inclined(128, 1.0, angle_deg.to_radians()), 1);
    let n = planes.plane_at(60.0, 64.0).unwrap().truncate();
    let along = Vec3::new(n.y, -n.x, 0.0);
    let base = Vec3::new(60.0, planes.height_at(60.0, 64.0).unwrap(), 64.0);
    let mut out = Vec::new();
    for (i, j, k) in (0..4).flat_map(|i| (0..3).flat_map(move |j| (0..4).map(move |k| (i, j, k)))) {
        let c = base + n * (0.5 + j as f32 * 0.995) + along * (i as f32 * 0.995) + Vec3::Z * (k as f32 * 0.995);
        out.push(particle(c, Vec3::ZERO));
    }
    (planes, out)
}

#[test]
fn block_below_its_friction_angle_stays_put_and_one_above_slides() {
    let g = grid(UVec3::splat(64));
    // A block of bonded snow: its grains do not roll over each other (μ_r ≥ 2·μ_p locks them);
    // a simple-cubic stack of free spheres would topple, which is not what this measures.
    let loose = granular(0.5, 0.5);
    let a = ActiveParams { dem: DemParams { rolling_friction: 10.0, ..loose.dem }, ..loose };
    let (planes, block) = block_on_incline(20.0);
    let u = uniform(&a, &g, &planes, block.len() as u32);
    // One run throughout: the contacts' history is what holds the stack.
    let mut cpu = CpuSim::new(g, block.len() as u32);
    cpu.append(&block);
    for _ in 0..(2.0 / u.dt) as u32 {
        cpu.step(&u, &planes);
    }
    let settle = cpu.particles.clone();
    for _ in 0..(20.0 / u.dt) as u32 {
        cpu.step(&u, &planes);
    }
    let drift = |a: &[Particle], b: &[Particle]| {
        let c = |ps: &[Particle]| ps.iter().map(|p| p.position()).sum::<Vec3>() / ps.len() as f32;
        c(a).distance(c(b))
    };
    let moved = drift(&settle, &cpu.particles);
    assert!(moved < 1e-3, "drift {moved} m over 20 s at 20° with μ 0.5");
    assert!(max_speed(&cpu.particles) < 1e-3);
    // Above the terrain's friction angle (26.6°) the same block slides away.
    let (planes, block) = block_on_incline(32.0);
    let u = uniform(&a, &g, &planes, block.len() as u32);
    let slid = cpu_steps(g, &planes, &u, &block, (2.0 / u.dt) as u32).particles;
    assert!(drift(&block, &slid) > 1.0, "slid {} m in 2 s at 32°", drift(&block, &slid));
}

/// How a heap is poured: rafts of `side` × `side` particles (spacing 1.3 m, each moved up to
/// 0.15 m), centred within 0.6 m of the axis so successive rafts do not land on top of each other,
/// one every `interval_s`, each `drop_m` above the highest particle near the axis.
#[derive(Clone, Copy, Debug)]
pub struct Pour {
    pub side: u32,
    pub interval_s: f32,
    pub drop_m: f32,
    /// Seed of the rafts' placement and jitter.
    pub seed: u64,
    /// Particle radius (m); spacing and jitter scale with it.
    pub radius: f32,
}

impl Pour {
    /// Rafts of 16 every 0.6 s from 1.5 m: the pour the README's angles of repose are measured by.
    pub const RAFTS: Self = Self { side: 4, interval_s: 0.6, drop_m: 1.5, seed: 7, radius: 0.5 };

    fn raft(&self, at: Vec3, rng: &mut Rng) -> Vec<Particle> {
        let s = self.scale();
        let centre = at + rng.vec3(Vec3::new(-0.6, 0.0, -0.6), Vec3::new(0.6, 0.0, 0.6)) * s;
        let half = (self.side as f32 - 1.0) / 2.0;
        (0..self.side * self.side)
            .map(|i| {
                let offset = Vec3::new((i % self.side) as f32 - half, 0.0, (i / self.side) as f32 - half) * 1.3 * s;
                let at = centre + offset + rng.vec3(Vec3::splat(-0.15), Vec3::splat(0.15)) * s;
                Particle::new(at, Vec3::ZERO, self.radius, PARTICLE_MASS * s * s * s)
            })
            .collect()
    }

    /// The same pour of particles of `radius`: every length scaled by radius / 0.5 m, the
    /// interval between rafts by its square root (the pour's free-fall times).
    pub fn of_radius(self, radius: f32) -> Self {
        let s = radius / self.radius;
        Self { radius, interval_s: self.interval_s * s.sqrt(), drop_m: self.drop_m * s, ..self }
    }

    /// The pour's lengths against the rafts' of 0.5 m particles.
    fn scale(&self) -> f32 {
        self.radius / 0.5
    }
}

/// The mass of a particle of radius 0.5 m (kg), as `common::particle` makes it.
const PARTICLE_MASS: f32 = 157.0;

/// What a pour gives: the particles, the angle of the heap's flank, and how long after the last
/// batch arrived every particle was under 1 mm/s (`None`: never within the run).
pub struct Heap {
    pub particles: Vec<Particle>,
    pub angle_deg: f32,
    pub rest_after_s: Option<f32>,
}

/// Pours `particles` particles as `how` says onto the axis of a flat field 128 particle radii
/// wide (64 m for 0.5 m particles), then lets the heap settle for `settle_s` (its rest time
/// counts from one interval after the last raft). The field scales with the particles because
/// f32 positions are what resolve a creep: at 32 m from the origin they are 3.8 µm apart, which a
/// particle at 1 mm/s crosses only every 3.8 ms, longer than the substep of small particles.
pub fn pour(a: &ActiveParams, how: Pour, particles: u32, settle_s: f32, on_gpu: bool) -> Heap {
    let planes = TerrainPlanes::from_heightmap(&Heightmap::flat(64, how.scale(), 0.0), 1);
    let g = SimGrid { dims: UVec3::new(64, 32, 64), cell_size: 2.0 * how.radius };
    let rafts = particles / (how.side * how.side);
    let capacity = rafts * how.side * how.side;
    let u = uniform(a, &g, &planes, capacity);
    let mut path = headless(on_gpu, g, capacity, &planes, u);
    let mut rng = Rng(how.seed);
    let axis = Vec3::new(32.0, 0.0, 32.0) * how.scale();
    let chunk = (how.interval_s / u.dt).round() as u32;
    let mut top = 0.0f32;
    for _ in 0..rafts {
        path.add(&how.raft(axis + Vec3::Y * (top + how.drop_m), &mut rng));
        path.step(chunk);
        let near = |p: &&Particle| p.is_alive() && p.position().with_y(0.0).distance(axis) < 3.5 * how.scale();
        top = path.particles().unwrap().iter().filter(near).map(|p| p.position().y).fold(0.0, f32::max);
    }
    let (mut rest_after_s, mut t) = (None, 0.0);
    let mut ps = path.particles().unwrap();
    let check = (0.1 / u.dt).round() as u32;
    while t < settle_s {
        path.step(check);
        t += check as f32 * u.dt;
        ps = path.particles().unwrap();
        if max_speed(&ps) < 1e-3 {
            rest_after_s.get_or_insert(t);
        } else {
            rest_after_s = None;
        }
    }
    Heap { angle_deg: repose_angle(&ps), particles: ps, rest_after_s }
}

/// Slope of the heap's flank (degrees): the least-squares slope of the highest particle top
/// against distance from the axis, over radial bins between 20 % and 80 % of the heap's radius.
pub fn repose_angle(ps: &[Particle]) -> f32 {
    let r = ps.iter().find(|p| p.is_alive()).map_or(0.0, |p| p.radius());
    let live: Vec<Vec3> = ps.iter().filter(|p| p.is_alive()).map(|p| p.position()).collect();
    let c = live.iter().copied().sum::<Vec3>() / live.len() as f32;
    let radial = |p: &Vec3| (p.with_y(0.0) - c.with_y(0.0)).length();
    let extent = live.iter().map(radial).fold(0.0, f32::max);
    let bins = 10;
    let mut top = vec![f32::NEG_INFINITY; bins];
    for p in &live {
        let b = (((radial(p) / extent) * bins as f32) as usize).min(bins - 1);
        top[b] = top[b].max(p.y + r);
    }
    let pts: Vec<(f32, f32)> = (2..8).filter(|&b| top[b].is_finite()).map(|b| ((b as f32 + 0.5) / bins as f32 * extent, top[b])).collect();
    let n = pts.len() as f32;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
    let (sxx, sxy) = pts.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x * x, b + x * y));
    let slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    (-slope).atan().to_degrees()
}

/// The angle of repose the README documents for the dry preset's contacts (μ_p 0.5, μ_r 0.4,
/// e 0.2) on ground of Coulomb μ 0.5, measured with `pour` (the README's table, `repose_table`).
const DOCUMENTED_REPOSE_DEG: f32 = 38.4;

/// How long after the last batch the poured heap of 0.5 m particles may take to come to rest
/// (s); a heap of snow granules is held to the 5 s (`GRANULE_REST_BOUND_S`). LAMMPS
/// (`pair_style granular` with the same contacts and pour, `crates/avalanche-run/lammps_heap_pour.py`) takes 10.5–13.9 s over six seeds, and 6.9–8.6 s
/// for a heap of 240. So the bound is set below LAMMPS's fastest seed. Ours takes 6.9–13.7 s over
/// the same seeds (`pour_seeds_table`; seed 7, the test's, 8.0 s; two seeds take longer than the
/// bound, as all of LAMMPS's do). Before contacts shared their history (9.2–11.3 s), surface
/// avalanches ran down the flanks for 7–8 s, the heap's potential energy fell steadily with no
/// energy gained, and one particle dropped on the rested heap's apex set 35–280 particles
/// sliding, the heap resting 3.5–5.6 s later.
const HEAP_REST_BOUND_S: f32 = 10.0;

#[test]
fn poured_heap_comes_to_rest_at_its_angle_of_repose() {
    let a = granular(SnowPreset::DRY_ICY.dem.friction, 0.5);
    let heap = pour(&a, Pour::RAFTS, 960, 10.0, false);
    let rest = heap.rest_after_s.expect("every particle under 1 mm/s");
    assert!(rest <= HEAP_REST_BOUND_S, "at rest {rest} s after the last batch");
    assert!((heap.angle_deg - DOCUMENTED_REPOSE_DEG).abs() <= 3.0, "angle of repose {}°, documented {DOCUMENTED_REPOSE_DEG}°", heap.angle_deg);
    // The paper's law lets the same heap creep on: no rest, a flatter pile.
    let paper = ActiveParams { dem: DemParams { model: ContactModel::Paper, ..a.dem }, ..a };
    let creeping = pour(&paper, Pour::RAFTS, 960, 10.0, false);
    assert!(creeping.rest_after_s.is_none(), "the paper's law does not rest");
    assert!(creeping.angle_deg < heap.angle_deg - 5.0, "paper heap {}° vs granular {}°", creeping.angle_deg, heap.angle_deg);
}

/// Radius of a snow granule (m): avalanche deposits are made of rounded snow granules of a few
/// centimetres to a few decimetres.
const GRANULE_RADIUS: f32 = 0.1;

/// The dry preset's contacts for particles of `radius`: the same friction, rolling resistance
/// and restitution, and the spring scaled by (radius / 0.5 m)², so that a particle's weight
/// presses its contacts together by the same fraction of its diameter as with 0.5 m particles
/// (m·g/k ∝ r³/r²: the same dimensionless stiffness k/(ρ·g·d²)). The substep follows the spring
/// and mass, so the pour is close to the 0.5 m pour with every time scaled by √(radius / 0.5 m).
fn granular_of_radius(radius: f32) -> ActiveParams {
    let s = radius / 0.5;
    let base = granular(SnowPreset::DRY_ICY.dem.friction, 0.5);
    let dem = DemParams { spring: base.dem.spring * s * s, ..base.dem };
    ActiveParams { dem, min_mass: PARTICLE_MASS * s * s * s, ..base }
}

/// How long after the last batch a heap of snow granules may take to come to rest (s): the
/// issue's 5 s. A heap's time scale is √(d/g), so the 0.5 m heap's 6.9–13.7 s over six seeds
/// become 3.1–6.1 s at a fifth of the size; measured, 2.5–4.3 s over the same six seeds
/// (`pour_sizes_table`), and LAMMPS with the same contacts and pour 4.4–5.8 s.
const GRANULE_REST_BOUND_S: f32 = 5.0;

#[test]
fn a_poured_heap_of_snow_granules_rests_within_five_seconds() {
    let heap = pour(&granular_of_radius(GRANULE_RADIUS), Pour::RAFTS.of_radius(GRANULE_RADIUS), 960, 8.0, false);
    let rest = heap.rest_after_s.expect("every particle under 1 mm/s");
    assert!(rest <= GRANULE_REST_BOUND_S, "at rest {rest} s after the last batch");
    // The angle is the 0.5 m heap's: it depends on the contacts' ratios, not on the size.
    assert!((heap.angle_deg - DOCUMENTED_REPOSE_DEG).abs() <= 3.0, "angle of repose {}°, documented {DOCUMENTED_REPOSE_DEG}°", heap.angle_deg);
}

#[test]
fn poured_heap_on_the_gpu_rests_like_the_cpu_one() {
    let (a, how) = (granular_of_radius(GRANULE_RADIUS), Pour::RAFTS.of_radius(GRANULE_RADIUS));
    let (cpu, gpu) = (pour(&a, how, 960, 8.0, false), pour(&a, how, 960, 8.0, true));
    let rest = gpu.rest_after_s.expect("the GPU heap comes to rest");
    println!("GPU: at rest {rest:.1} s after the last batch, {:.1}° (CPU {:?} s, {:.1}°)", gpu.angle_deg, cpu.rest_after_s, cpu.angle_deg);
    assert!(rest <= GRANULE_REST_BOUND_S, "at rest {rest} s after the last batch");
    assert!((gpu.angle_deg - cpu.angle_deg).abs() <= 2.0, "GPU {}° vs CPU {}°", gpu.angle_deg, cpu.angle_deg);
    assert_eq!(gpu.particles.iter().filter(|p| p.is_alive()).count(), cpu.particles.iter().filter(|p| p.is_alive()).count());
}

/// For each particle of `gpu`, the slot of the particle of `cpu` at (nearly) the same place.
fn slot_map(gpu: &[Particle], cpu: &[Particle]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..cpu.len()).collect();
    order.sort_by(|&a, &b| cpu[a].pos_radius.x.total_cmp(&cpu[b].pos_radius.x));
    gpu.iter()
        .map(|p| {
            let x = p.pos_radius.x;
            let start = order.partition_point(|&i| cpu[i].pos_radius.x < x - 0.3);
            *order[start..]
                .iter()
                .take_while(|&&i| cpu[i].pos_radius.x <= x + 0.3)
                .min_by(|&&a, &&b| cpu[a].position().distance(p.position()).total_cmp(&cpu[b].position().distance(p.position())))
                .expect("a CPU particle near every GPU one")
        })
        .collect()
}

#[test]
fn granular_substeps_and_history_match_the_cpu_oracle() {
    let g_ = gpu();
    let planes = flat(64);
    let g = grid(UVec3::new(64, 32, 64));
    // Weak rolling resistance, so that many particles roll as well as stick and slide.
    let loose = granular(0.5, 0.5);
    let a = ActiveParams { dem: DemParams { rolling_friction: 0.05, ..loose.dem }, ..loose };
    // A collapsing pile: many lasting contacts, sticking and sliding.
    let mut rng = Rng(3);
    let pile: Vec<Particle> = (0..1600)
        .map(|i| {
            let (x, z, y) = ((i % 16) as f32, ((i / 16) % 10) as f32, (i / 160) as f32);
            particle(Vec3::new(24.5 + x * 1.002, 0.52 + y * 1.002, 27.5 + z * 1.002) + rng.vec3(Vec3::splat(-0.03), Vec3::splat(0.03)), Vec3::ZERO)
        })
        .collect();
    let u = uniform(&a, &g, &planes, pile.len() as u32);
    let warm = cpu_steps(g, &planes, &u, &pile, 150).particles;
    let n = warm.len() as u32;
    let mut sim = bevy_avalanche::sim::gpu::GpuSim::new(&g_.device, g, n).unwrap();
    sim.upload_terrain(&g_.device, &planes).unwrap();
    sim.write_particles(&g_.queue, 0, &warm);
    sim.write_uniform(&g_.device, &g_.queue, &u, n).unwrap();
    let mut cpu = CpuSim::new(g, n);
    cpu.append(&warm);
    // Two submissions, so the history's parity carries across them.
    for k in [9, 15] {
        let mut encoder = g_.device.create_command_encoder(&Default::default());
        sim.encode_substeps(&mut encoder, k);
        g_.queue.submit([encoder.finish()]);
        for _ in 0..k {
            cpu.step(&u, &planes);
        }
    }
    let read = |b: &wgpu::Buffer, bytes: u64| bevy_avalanche::compute::read_buffer_blocking(&g_.device, &g_.queue, b, bytes).unwrap();
    let particles: Vec<Particle> = bytemuck::pod_collect_to_vec(&read(&sim.particles, n as u64 * 32));
    let history = sim.read_history(&g_.device, &g_.queue, n).unwrap();
    let to_cpu = slot_map(&particles, &cpu.particles);
    let (mut contacts, mut displaced, mut spinning) = (0, 0, 0);
    for (j, p) in particles.iter().enumerate() {
        let q = &cpu.particles[to_cpu[j]];
        assert!(p.position().distance(q.position()) < 1e-4, "slot {j}: {} vs {}", p.position(), q.position());
        assert!(p.velocity().distance(q.velocity()) < 1e-3, "slot {j}: {} vs {}", p.velocity(), q.velocity());
        let (mine, theirs) = (&history[j], &cpu.history[to_cpu[j]]);
        let spin = |h: &ParticleHistory| Vec3::from_array(h.spin);
        assert!(spin(mine).distance(spin(theirs)) < 1e-3, "slot {j}: spin {} vs {}", spin(mine), spin(theirs));
        spinning += (spin(mine).length() > 1e-3) as u32;
        let (mine, theirs) = (&mine.contacts, &theirs.contacts);
        let live = |h: &[ContactSlot]| h.iter().filter(|e| e.partner != 0).count();
        assert_eq!(live(mine), live(theirs), "slot {j}: contacts remembered");
        for e in mine.iter().filter(|e| e.partner != 0) {
            let partner = to_cpu[e.partner as usize - 1] as u32 + 1;
            let f = theirs.iter().find(|f| f.partner == partner).unwrap_or_else(|| panic!("slot {j}: the CPU lacks a contact"));
            assert!(Vec3::from_array(e.xi).distance(Vec3::from_array(f.xi)) < 1e-6, "slot {j}: ξ {:?} vs {:?}", e.xi, f.xi);
            contacts += 1;
            displaced += (Vec3::from_array(e.xi).length() > 1e-5) as u32;
        }
    }
    // Each contact once, by the particle of the lower slot.
    assert!(contacts > n, "{contacts} remembered contacts among {n} particles");
    assert!(displaced > n / 2, "displacements accumulate: {displaced} of {contacts}");
    assert!(spinning > n / 20, "particles roll: {spinning} of {n} spin");
}

/// The raft pour of the README's comparison with LAMMPS over six seeds (the same seeds as
/// `crates/avalanche-run/lammps_heap_pour.py --seed N`, though not the same random rafts):
/// `cargo test -- --ignored pour_seeds_table --nocapture`.
#[test]
#[ignore = "a table for the README (about 10 minutes)"]
fn pour_seeds_table() {
    let a = granular(SnowPreset::DRY_ICY.dem.friction, 0.5);
    println!("| seed | angle of repose | every particle < 1 mm/s after |");
    println!("|---|---|---|");
    for seed in [7, 1, 2, 3, 4, 5] {
        let heap = pour(&a, Pour { seed, ..Pour::RAFTS }, 960, 20.0, false);
        let rest = heap.rest_after_s.map_or("not within 20 s".into(), |t| format!("{t:.1} s"));
        println!("| {seed} | {:.1}° | {rest} |", heap.angle_deg);
    }
}

/// The pour of `Pour::RAFTS` with particles of 0.5, 0.25 and 0.1 m over the six seeds, the
/// contacts scaled as `granular_of_radius` says (the README's note on the heap's size):
/// `cargo test -- --ignored pour_sizes_table --nocapture`.
#[test]
#[ignore = "a table for the README (about 3 minutes)"]
fn pour_sizes_table() {
    println!("| radius | spring | substep | seed | angle of repose | every particle < 1 mm/s after |");
    println!("|---|---|---|---|---|---|");
    for radius in [0.5, 0.25, GRANULE_RADIUS] {
        let a = granular_of_radius(radius);
        let dt = uniform(&a, &grid(UVec3::splat(16)), &flat(16), 2).dt;
        for seed in [7, 1, 2, 3, 4, 5] {
            let heap = pour(&a, Pour { seed, ..Pour::RAFTS }.of_radius(radius), 960, 20.0 * (radius / 0.5).sqrt(), false);
            let rest = heap.rest_after_s.map_or("not within the run".into(), |t| format!("{t:.1} s"));
            println!("| {radius} m | {:.0} N/m | {:.2} ms | {seed} | {:.1}° | {rest} |", a.dem.spring, dt * 1e3, heap.angle_deg);
        }
    }
}

/// The angle of repose and the time to rest for several μ_p and restitutions (the README's
/// table): `cargo test -- --ignored repose_table --nocapture`.
#[test]
#[ignore = "prints a table; about 4 minutes"]
fn repose_table() {
    println!("| μ_p | μ_r | angle of repose | every particle < 1 mm/s after the last batch |");
    println!("|---|---|---|---|");
    for (mu, mr) in [(0.3f32, 0.0f32), (0.3, 0.1), (0.3, 0.2), (0.3, 10.0), (0.5, 0.2), (0.5, 0.4), (0.5, 10.0), (0.6, 0.5)] {
        let a = ActiveParams { dem: DemParams { rolling_friction: mr, ..granular(mu, 0.5).dem }, ..granular(mu, 0.5) };
        let heap = pour(&a, Pour::RAFTS, 960, 12.0, false);
        let rest = heap.rest_after_s.map_or("not within 12 s".into(), |t| format!("{t:.1} s"));
        println!("| {mu} | {mr} | {:.1}° | {rest} |", heap.angle_deg);
    }
}

/// The same 960 particles poured in smaller rafts or one at a time, at the rafts' rate or half
/// of it (the README's note on pouring): `cargo test -- --ignored pour_table --nocapture`. The rest
/// time counts from the last raft's arrival (its fall from `drop_m`).
#[test]
#[ignore = "prints a table; about a minute"]
fn pour_table() {
    println!("| raft | every | from | μ_r | angle of repose | every particle < 1 mm/s after the last arrival |");
    println!("|---|---|---|---|---|---|");
    let pours = [
        (Pour::RAFTS, 0.4),
        (Pour { side: 2, interval_s: 0.15, drop_m: 1.5, ..Pour::RAFTS }, 0.4),
        (Pour { side: 2, interval_s: 0.3, drop_m: 1.5, ..Pour::RAFTS }, 0.4),
    ];
    let singles = [0.4, 1.0].map(|mr| (Pour { side: 1, interval_s: 0.075, drop_m: 1.0, ..Pour::RAFTS }, mr));
    for (how, mr) in pours.into_iter().chain(singles).chain([(Pour { side: 2, interval_s: 0.15, drop_m: 1.5, ..Pour::RAFTS }, 1.0)]) {
        let a = ActiveParams { dem: DemParams { rolling_friction: mr, ..granular(0.5, 0.5).dem }, ..granular(0.5, 0.5) };
        let heap = pour(&a, how, 960, 20.0, false);
        let arrival = how.interval_s - (2.0 * how.drop_m / 9.81).sqrt();
        let rest = heap.rest_after_s.map_or("not within 20 s".into(), |t| format!("{:.1} s", t + arrival));
        println!("| {0} × {0} | {1} s | {2} m | {mr} | {3:.1}° | {rest} |", how.side, how.interval_s, how.drop_m, heap.angle_deg);
    }
}

/// A quasi-two-dimensional column collapse: a column `l0` m long (x) behind a gate, in a channel
/// 4 m wide (z) between smooth walls, on flat ground of Coulomb μ 0.3. The column is laid loose
/// (a lattice 1.3 m apart across, 1.05 m up, jittered, 1.25·`a`·`l0` high as laid) and
/// settles behind the gate until under 1 cm/s (10 s at most); the gate is then removed. Returns the settled aspect ratio H0/L0 and the
/// normalised runout (L∞ − L0)/L0, measured once every particle is under 1 mm/s (or after 20 s).
fn column_collapse(dem: DemParams, a: f32, l0: f32, on_gpu: bool) -> (f32, f32) {
    use bevy_avalanche::coupling::SnowShape;
    use bevy_avalanche::sim::bodies::scene::BodyScene;
    let planes = flat(128);
    let g = grid(UVec3::new(128, 64, 16));
    let (x0, z0, width) = (10.0f32, 60.0f32, 4.0f32);
    let h_rain = 1.25 * a * l0;
    let walls = |gate: bool| {
        let mut shape_planes = Vec::new();
        let mut wall = |centre: Vec3, half: Vec3| {
            let mut b = SnowShape::Cuboid { half_extents: half }.gpu_body(&mut shape_planes);
            b.position = centre;
            b.rotation = bevy::math::Quat::IDENTITY.into();
            (b.friction, b.restitution) = (0.0, 0.0);
            b
        };
        let mut bodies = vec![
            wall(Vec3::new(x0 - 1.0, h_rain, z0 + 0.5 * width), Vec3::new(1.0, h_rain + 2.0, 0.5 * width + 2.0)),
            wall(Vec3::new(64.0, h_rain, z0 - 1.0), Vec3::new(60.0, h_rain + 2.0, 1.0)),
            wall(Vec3::new(64.0, h_rain, z0 + width + 1.0), Vec3::new(60.0, h_rain + 2.0, 1.0)),
        ];
        if gate {
            bodies.push(wall(Vec3::new(x0 + l0 + 1.0, h_rain, z0 + 0.5 * width), Vec3::new(1.0, h_rain + 2.0, 0.5 * width + 2.0)));
        }
        std::sync::Arc::new(BodyScene::build(bodies, shape_planes, 0.5, 1.0, 1e-3))
    };
    let mut rng = Rng(17);
    let (s, sy) = (1.3, 1.05);
    let (nx, nz) = ((l0 / s) as u32, (width / s) as u32);
    let ny = (h_rain / sy).ceil() as u32;
    let column: Vec<Particle> = (0..nx * ny * nz)
        .map(|i| {
            let (ix, iy, iz) = (i % nx, (i / nx) % ny, i / (nx * ny));
            let c = Vec3::new(x0 + 0.65 + ix as f32 * s, 0.55 + iy as f32 * sy, z0 + 0.65 + iz as f32 * s);
            particle(c + rng.vec3(Vec3::new(-0.14, 0.0, -0.14), Vec3::new(0.14, 0.02, 0.14)), Vec3::ZERO)
        })
        .collect();
    let terrain = TerrainContact { friction_law: FrictionLaw::Coulomb, coulomb_mu: 0.3, attraction: 0.0, ..SnowPreset::DRY_ICY.terrain };
    let active = ActiveParams::try_new(dem, terrain, SimSettings::default(), 157.0).unwrap();
    let u = uniform(&active, &g, &planes, column.len() as u32);
    let n = column.len() as u32;
    let mut path = headless(on_gpu, g, n, &planes, u);
    path.add(&column);
    path.set_bodies(walls(true)).unwrap();
    let chunk = (0.2 / u.dt) as u32;
    for _ in 0..50 {
        path.step(chunk);
        if max_speed(&path.particles().unwrap()) < 0.01 {
            break;
        }
    }
    let top = |ps: &[Particle]| {
        let mut ys: Vec<f32> = ps.iter().filter(|p| p.is_alive()).map(|p| p.position().y + 0.5).collect();
        ys.sort_by(f32::total_cmp);
        ys[((ys.len() as f32 * 0.98) as usize).min(ys.len() - 1)]
    };
    let h0 = top(&path.particles().unwrap());
    path.set_bodies(walls(false)).unwrap();
    for _ in 0..100 {
        path.step(chunk);
        if max_speed(&path.particles().unwrap()) < 1e-3 {
            break;
        }
    }
    // The front: the farthest particle's leading edge (the 0.5 % farthest are outliers).
    let mut xs: Vec<f32> = path.particles().unwrap().iter().filter(|p| p.is_alive()).map(|p| p.position().x + 0.5).collect();
    xs.sort_by(f32::total_cmp);
    let front = xs[((xs.len() as f32 * 0.995) as usize).min(xs.len() - 1)];
    (h0 / l0, (front - x0 - l0) / l0)
}

/// Quasi-two-dimensional column collapse against the published fits of Lube et al. (2005) and
/// Lajeunesse et al. (2005), both regimes, settled aspect ratios 0.5 to 8, for μ_p 0.5 and
/// μ_r 0.2 (a heap of 36°, like the experiments' sands): the normalised runout lies between them,
/// within 5 % (each fit's constant depends on the material, Balmforth & Kerswell 2005), and most
/// columns strictly between them.
/// Columns are at least 16 particles high, as the runout also depends on the column's size in
/// grains (Warnett et al. 2014); at 8 the squat ones stop 20–35 % short. Prints the table with
/// `--nocapture`.
#[test]
fn column_collapse_lies_between_the_published_fits() {
    let lube = |a: f32| {
        if a < 2.3 { 1.2 * a } else { 1.9 * a.powf(2.0 / 3.0) }
    };
    let lajeunesse = |a: f32| {
        if a < 3.0 { 1.8 * a } else { 2.3 * a.powf(2.0 / 3.0) }
    };
    let dem = DemParams { rolling_friction: 0.2, ..SnowPreset::DRY_ICY.dem };
    println!("| μ_p | μ_r | a = H0/L0 | (L∞ − L0)/L0 | Lube et al. 2005 | Lajeunesse et al. 2005 |");
    println!("|---|---|---|---|---|---|");
    // Laid loose, the columns settle to about 0.65 (squat) to 0.4 (tall) of their laid height.
    let cases: Vec<(f32, f32)> = [0.7f32, 1.4, 2.8, 5.6, 11.0, 19.0].iter().map(|&a| column_collapse(dem, a, (16.0 / a).max(6.0), false)).collect();
    for &(a, runout) in &cases {
        println!("| {} | {} | {a:.2} | {runout:.2} | {:.2} | {:.2} |", dem.friction, dem.rolling_friction, lube(a), lajeunesse(a));
    }
    let (lo, hi) = (cases.first().unwrap().0, cases.last().unwrap().0);
    assert!(lo < 0.5 && hi > 7.8, "settled aspect ratios {lo:.2} to {hi:.2} span 0.5 to 8");
    for &(a, runout) in &cases {
        let (lo, hi) = (0.95 * lube(a), 1.05 * lajeunesse(a));
        assert!((lo..=hi).contains(&runout), "a = {a:.2}: runout {runout:.2} outside [{lo:.2}, {hi:.2}]");
    }
    let between = cases.iter().filter(|&&(a, runout)| (lube(a)..=lajeunesse(a)).contains(&runout)).count();
    assert!(between >= 4, "{between} of {} runouts strictly between the fits", cases.len());
}

/// The GPU path collapses a column like the CPU oracle: the same settled aspect ratio and runout.
#[test]
fn column_collapse_on_the_gpu_runs_out_like_the_cpu_one() {
    let dem = DemParams { rolling_friction: 0.2, ..SnowPreset::DRY_ICY.dem };
    let ((a_cpu, cpu), (a_gpu, gpu)) = (column_collapse(dem, 2.8, 6.0, false), column_collapse(dem, 2.8, 6.0, true));
    println!("a = {a_cpu:.2} (GPU {a_gpu:.2}): runout {cpu:.2} (GPU {gpu:.2})");
    assert!((a_gpu - a_cpu).abs() < 0.05 * a_cpu, "settled a: GPU {a_gpu} vs CPU {a_cpu}");
    assert!((gpu - cpu).abs() < 0.05 * cpu, "runout: GPU {gpu} vs CPU {cpu}");
}

/// A simple-cubic block 6 particles high of the least elastic snow allowed (e = 0.02: ζ_n 3.3,
/// ζ_t 5.8) rests at `ActiveParams::stable_dt`; at t_c/16 (3.9 ms), what the contact time alone
/// allows, its dashpots shake it apart. Rolling is locked (bonded snow) so the stack stands.
#[test]
fn a_packed_block_of_the_least_elastic_snow_rests_at_the_substep_its_dashpots_allow() {
    let loose = granular(0.5, 0.5);
    let a = ActiveParams { dem: DemParams { restitution: 0.02, rolling_friction: 10.0, ..loose.dem }, ..loose };
    let planes = flat(32);
    let g = grid(UVec3::splat(32));
    let block = crate::common::block(Vec3::new(12.0, 0.5, 12.0), 6, 6, 6, &mut Rng(3));
    let top = |ps: &[Particle]| ps.iter().map(|p| p.position().y).fold(f32::MIN, f32::max);
    let run = |dt: f32| {
        let mut u = uniform(&a, &g, &planes, block.len() as u32);
        u.dt = dt;
        cpu_steps(g, &planes, &u, &block, (3.0 / dt) as u32).particles
    };
    let t_c = a.dem.contact_time(a.min_mass);
    assert!(a.stable_dt() < 0.5 * t_c / 16.0, "Δt {} s, t_c/16 {} s", a.stable_dt(), t_c / 16.0);
    let rested = run(a.stable_dt());
    assert!(max_speed(&rested) < 1e-3, "max speed {} m/s after 3 s", max_speed(&rested));
    // Settled under its own weight by millimetres a layer, not collapsed.
    assert!((top(&block) - top(&rested)).abs() < 0.2, "top {} m from {} m", top(&rested), top(&block));
    let shaken = run(t_c / 16.0);
    assert!(max_speed(&shaken) > 0.1, "at t_c/16 the block stays at {} m/s", max_speed(&shaken));
}
