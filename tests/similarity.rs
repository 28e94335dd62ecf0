//! AvaFrame's similarity-solution case: a parabolic cap of snow released from rest on an inclined
//! plane glides and spreads as Hutter et al. (1993) solve it.

use bevy::math::{Quat, Vec3};
use bevy_avalanche::coupling::SnowShape;
use bevy_avalanche::params::{ActiveParams, DemParams, FrictionLaw, SimSettings, SnowPreset, TerrainContact};
use bevy_avalanche::sim::bodies::scene::BodyScene;
use bevy_avalanche::sim::grid::SimGrid;
use bevy_avalanche::sim::layout::Particle;
use bevy_avalanche::sim::spawn::release_spacing;
use bevy_avalanche::terrain::{Heightmap, TerrainPlanes};

use crate::common::{Rng, headless, uniform};

/// The similarity solution of a cap `h = H·(1 − x²/L² − y²/L²)` (slope-normal, x down the slope)
/// released from rest on a plane inclined at `zeta` with basal friction angle `delta`, its earth
/// pressure coefficients 1 (AvaFrame's `flagEarth = False`, the isotropic pressure of com1DFA):
/// Hutter, Siegel, Savage & Nohguchi (1993), Acta Mechanica 100:37, as AvaFrame's
/// `ana1Tests/simiSolTest.py` solves it. Lengths in units of L, time in units of sqrt(L/g).
struct Similarity {
    /// sin ζ − cos ζ·tan δ: the centre's acceleration (g).
    a_minus_c: f64,
    /// ε·cos ζ with ε = H/L: the spreading's pressure coefficient (B and D of Eq. 3.2).
    b: f64,
    /// cos ζ·tan δ.
    c: f64,
    /// (A − C)/A.
    e: f64,
}

impl Similarity {
    fn new(zeta: f64, delta: f64, eps: f64) -> Self {
        let (a, c) = (zeta.sin(), zeta.cos() * delta.tan());
        Self { a_minus_c: a - c, b: eps * zeta.cos(), c, e: (a - c) / a }
    }

    /// The cap's stretch along and across the slope, (g, f), at time `tau`: the early-time series
    /// up to τ 0.1 (the equations are singular at 0), then fourth-order Runge–Kutta.
    fn stretch(&self, tau: f64) -> (f64, f64) {
        let t1 = 0.1f64.min(tau);
        let (b, d) = (self.b, self.b);
        let mut s = [1.0 + b * t1 * t1, 2.0 * b * t1, 1.0 + d * self.e * t1 * t1, 2.0 * d * self.e * t1];
        let rhs = |t: f64, s: [f64; 4]| {
            let (g, gp, f, fp) = (s[0], s[1], s[2], s[3]);
            [gp, 2.0 * b / (g * g * f), fp, 2.0 * d / (g * f * f) - self.c * fp / (self.a_minus_c * t)]
        };
        let steps = ((tau - t1) / 1e-4).ceil().max(0.0) as usize;
        let dt = if steps > 0 { (tau - t1) / steps as f64 } else { 0.0 };
        let add = |s: [f64; 4], k: [f64; 4], h: f64| std::array::from_fn::<f64, 4, _>(|i| s[i] + h * k[i]);
        let mut t = t1;
        for _ in 0..steps {
            let k1 = rhs(t, s);
            let k2 = rhs(t + 0.5 * dt, add(s, k1, 0.5 * dt));
            let k3 = rhs(t + 0.5 * dt, add(s, k2, 0.5 * dt));
            let k4 = rhs(t + dt, add(s, k3, dt));
            s = std::array::from_fn(|i| s[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
            t += dt;
        }
        (s[0], s[2])
    }

    /// The slope-normal thickness (units of H) at (x, y) from the cap's initial centre at `tau`.
    fn thickness(&self, x: f64, y: f64, tau: f64) -> f64 {
        let (g, f) = self.stretch(tau);
        let xc = 0.5 * self.a_minus_c * tau * tau;
        ((1.0 - ((x - xc) / g).powi(2) - (y / f).powi(2)) / (f * g)).max(0.0)
    }
}

/// The stretch factors from the time series are those the equations give: at early times the
/// series itself, and the centre's glide (A − C)·τ²/2.
#[test]
fn the_similarity_solution_starts_as_its_early_time_series() {
    let s = Similarity::new(35f64.to_radians(), 25f64.to_radians(), 0.05);
    let tau = 0.05;
    let (g, f) = s.stretch(tau);
    assert!((g - (1.0 + s.b * tau * tau)).abs() < 1e-12 && (f - (1.0 + s.b * s.e * tau * tau)).abs() < 1e-12);
    // Mass is conserved: ∫h = π/2·H·L² whatever g and f, so the peak is 1/(f·g).
    let (g, f) = s.stretch(1.75);
    assert!(g > 1.1 && f > 1.0 && g > f, "the cap spreads, more along the slope: g {g}, f {f}");
    assert!((s.thickness(0.5 * s.a_minus_c * 1.75 * 1.75, 0.0, 1.75) - 1.0 / (f * g)).abs() < 1e-12);
}

/// AvaFrame's `avaSimilaritySol` (its `simiSol_com1DFACfg.ini`): a cap 4 m thick and 80 m in
/// radius on a 35° plane, basal friction angle 25°, earth pressure coefficients 1, compared 5 s
/// after the release. Ours: the half of the cap on one side of its axis against a smooth wall (a
/// symmetry plane: the contacts are frictionless, for the solution's isotropic pressure), particles
/// of radius 0.5 m in columns of the cap's local thickness, depth-averaged Coulomb friction
/// (Voellmy at its largest ξ, 10⁵ m/s²) with the earth pressure of the solution (k = 1). The
/// columns settle first, held by basal friction μ 1. Prints the centre of mass's glide against
/// (A − C)·g·t²/2 (exact for any internal forces) and the friction it implies, the cap's spread
/// along and across the slope against g(t) and f(t) (the ratio of its second moments to the
/// settled cap's), and the thickness's relative L2 error on 4 m cells (`cargo test similarity --
/// --nocapture`; about a minute); holds the friction within 2 % of tan δ, each spread within 3 %
/// of the solution's and the L2 error under 0.12. Without the earth pressure the cap spreads a
/// third as much as the solution and fails the last two (see the README).
#[test]
fn a_released_cap_glides_and_spreads_as_the_similarity_solution() {
    similarity_case(false);
}

/// The same on the GPU path, held to the same tolerances (`cargo test -- --ignored
/// on_the_gpu_the_cap --nocapture`). Not in the default run: lavapipe took 192 s, where the CPU
/// path takes about 35; it printed the CPU path's figures within 0.01.
#[test]
#[ignore = "about 3 minutes on lavapipe"]
fn on_the_gpu_the_cap_glides_and_spreads_as_on_the_cpu() {
    similarity_case(true);
}

/// Releases the half cap on `on_gpu`'s path, prints the comparison and holds the glide's friction
/// within 2 % of tan δ, the spreads within 3 % and the thickness's relative L2 error under 0.12.
fn similarity_case(on_gpu: bool) {
    let (zeta, delta, big_l, big_h, t_end, r, rho) = (35f32.to_radians(), 25f32.to_radians(), 80.0f32, 4.0f32, 5.0f32, 0.5f32, 200.0f32);
    let cos = zeta.cos();
    let map = Heightmap::inclined(256, 1.0, zeta);
    let depth = 120;
    let planes = TerrainPlanes::from_heightmap(&Heightmap { depth, heights: map.heights[..257 * depth as usize].to_vec(), ..map }, 1);
    // The cap's centre (world x, z); the symmetry wall's face at z = z0.
    let (x0, z0) = (70.0f32, 4.0f32);
    let ground = |x: f32| planes.plane_at(x, z0 + 1.0).map(|p| (p.w - p.x * x - p.z * (z0 + 1.0)) / p.y).unwrap();
    // Columns 2.5 r apart, each particle moved up to 0.2 r across: no two touch, and the columns,
    // which would stand as frictionless stacks carrying no pressure across, fall into a packing.
    let (spacing, layer) = (2.5 * r, release_spacing(r));
    let mut rng = Rng(3);
    let mut particles = Vec::new();
    let columns = (big_l / cos / spacing).ceil() as i32;
    for ix in -columns..=columns {
        for iz in 0..(big_l / spacing).ceil() as i32 {
            let (x, z) = (x0 + ix as f32 * spacing, z0 + (iz as f32 + 0.5) * spacing);
            let (sx, sy) = ((x - x0) / cos, z - z0);
            let h = big_h * (1.0 - (sx / big_l).powi(2) - (sy / big_l).powi(2));
            if h <= 0.0 {
                continue;
            }
            // The column's vertical height over a horizontal spacing² holds h·spacing²/cos ζ.
            let vertical = h / cos;
            let layers = (vertical / layer).round().max(1.0) as u32;
            let mass = rho * spacing * spacing * vertical / layers as f32;
            for k in 0..layers {
                let (jx, jz) = (rng.range(-0.2, 0.2) * r, rng.range(-0.2, 0.2) * r);
                let y = ground(x + jx) + r * 1.001 / cos + k as f32 * layer;
                particles.push(Particle::new(Vec3::new(x + jx, y, z + jz), Vec3::ZERO, r, mass));
            }
        }
    }
    let released: f32 = particles.iter().map(|p| p.mass()).sum();
    let mut shape_planes = Vec::new();
    let mut wall = SnowShape::Cuboid { half_extents: Vec3::new(128.0, 120.0, 1.0) }.gpu_body(&mut shape_planes);
    (wall.position, wall.rotation, wall.friction, wall.restitution) = (Vec3::new(128.0, 90.0, z0 - 1.0), Quat::IDENTITY.into(), 0.0, 0.0);
    let scene = std::sync::Arc::new(BodyScene::build(vec![wall], shape_planes, r, 1.0, 1e-3));
    let dem = DemParams { friction: 0.0, rolling_friction: 0.0, ..SnowPreset::DRY_ICY.dem };
    let terrain = TerrainContact {
        friction_law: FrictionLaw::Voellmy,
        coulomb_mu: delta.tan(),
        voellmy_xi: 1e5,
        attraction: 0.0,
        earth_pressure: 1.0,
        ..SnowPreset::DRY_ICY.terrain
    };
    let active = |mu: f32| ActiveParams::try_new(dem, TerrainContact { coulomb_mu: mu, ..terrain }, SimSettings::default(), particles[0].mass()).unwrap();
    let n = particles.len() as u32;
    let g = SimGrid::for_particles(Vec3::new(256.0, 64.0, depth as f32), 2.0 * r, n as u64);
    let u = uniform(&active(delta.tan()), &g, &planes, n);
    // The lattice first settles into a packing (which carries the pressure across the slope as well
    // as down it), held in place by basal friction μ 1, above the tan ζ + 2H/L = 0.80 that gravity
    // down the slope and the pressure gradient's push ask at most, so the cap keeps its shape (the
    // settled spread prints 1.001 along and 1.000 across).
    let mut path = headless(on_gpu, g, n, &planes, uniform(&active(1.0), &g, &planes, n));
    path.add(&particles);
    path.set_bodies(scene).unwrap();
    for _ in 0..12 {
        path.step((0.25 / u.dt) as u32);
        if path.particles().unwrap().iter().map(|p| p.velocity().length()).fold(0.0, f32::max) < 0.05 {
            break;
        }
    }
    let settled = path.particles().unwrap();
    path.set_uniform(u).unwrap();
    path.step((t_end / u.dt).round() as u32);
    let live: Vec<Particle> = path.particles().unwrap().into_iter().filter(|p| p.is_alive()).collect();
    assert!(live.iter().map(|p| p.mass()).sum::<f32>() > 0.999 * released, "no snow lost");

    // Slope coordinates from the cap's initial centre: x down the slope, y across it.
    let slope = |p: &Particle| ((p.position().x - x0) / cos, p.position().z - z0);
    // The mass-weighted centre down the slope and second moments about it and the axis.
    let moments = |ps: &[Particle]| {
        let m: f64 = ps.iter().map(|p| p.mass() as f64).sum();
        let mean = |f: &dyn Fn(f32, f32) -> f32| ps.iter().map(|p| f(slope(p).0, slope(p).1) as f64 * p.mass() as f64).sum::<f64>() / m;
        let xc = mean(&|x, _| x);
        (xc, mean(&|x, _| x * x) - xc * xc, mean(&|_, y| y * y))
    };
    let (xc0, var_x0, var_y0) = moments(&settled);
    let (xc, var_x, var_y) = moments(&live);
    let xc = xc - xc0;
    let s = Similarity::new(zeta as f64, delta as f64, (big_h / big_l) as f64);
    let time = (big_l as f64 / 9.81).sqrt();
    let tau = t_end as f64 / time;
    let (g_a, f_a) = s.stretch(tau);
    let xc_a = 0.5 * s.a_minus_c * tau * tau * big_l as f64;
    let mu = zeta.tan() as f64 - 2.0 * xc / (9.81 * cos as f64 * (t_end as f64).powi(2));
    // The settled cap's own spread stands for g = f = 1 (the lattice's is within 1 % of a cap's).
    let (g_ours, f_ours) = ((var_x / var_x0).sqrt(), (var_y / var_y0).sqrt());
    println!("settled cap: spread {:.3} along, {:.3} across (a cap of 80 m: 1)", (6.0 * var_x0).sqrt() / big_l as f64, (6.0 * var_y0).sqrt() / big_l as f64);
    // Thickness on 4 m cells of the slope (the half y ≥ 0): released volume per area.
    let cell = 4.0f32;
    let (nx, ny) = (80usize, 30usize);
    let mut bins = vec![0.0f64; nx * ny];
    for p in &live {
        let (x, y) = slope(p);
        let (i, j) = (((x + 120.0) / cell).floor(), (y / cell).floor());
        if (0.0..nx as f32).contains(&i) && (0.0..ny as f32).contains(&j) {
            bins[j as usize * nx + i as usize] += (p.mass() / rho / (cell * cell)) as f64;
        }
    }
    let (mut err, mut norm) = (0.0, 0.0);
    for (k, h) in bins.iter().enumerate() {
        let (x, y) = (((k % nx) as f32 + 0.5) * cell - 120.0, ((k / nx) as f32 + 0.5) * cell);
        let exact = big_h as f64 * s.thickness((x / big_l) as f64, (y / big_l) as f64, tau);
        err += (h - exact).powi(2);
        norm += exact * exact;
    }
    let l2 = (err / norm).sqrt();
    println!("{n} particles of {r} m radius (half the cap), t = {t_end} s after the release, {} path", if on_gpu { "GPU" } else { "CPU" });
    println!("| quantity | analytic | ours |");
    println!("|---|---|---|");
    println!("| centre of mass glide down the slope (m) | {xc_a:.2} | {xc:.2} |");
    println!("| mean basal friction coefficient it implies | {:.4} | {mu:.4} |", delta.tan());
    println!("| spread along the slope, g | {g_a:.3} | {g_ours:.3} |");
    println!("| spread across the slope, f | {f_a:.3} | {f_ours:.3} |");
    println!("| peak thickness (m) | {:.2} | {:.2} |", big_h as f64 / (f_a * g_a), bins.iter().fold(0.0f64, |a, b| a.max(*b)));
    println!("| thickness, relative L2 error on {cell} m cells | — | {l2:.3} |");
    assert!((mu - delta.tan() as f64).abs() < 0.02 * delta.tan() as f64, "mean basal friction {mu}, tan δ {}", delta.tan());
    assert!((g_ours / g_a - 1.0).abs() < 0.03, "spread along the slope {g_ours}, the solution's {g_a}");
    assert!((f_ours / f_a - 1.0).abs() < 0.03, "spread across the slope {f_ours}, the solution's {f_a}");
    assert!(l2 < 0.12, "thickness's relative L2 error {l2}");
}
