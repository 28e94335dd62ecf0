//! Marching cubes: generated case tables, the GPU mesher against the CPU reference, and the
//! surface of a single particle against its analytic sphere.

use std::collections::HashMap;

use bevy::math::{UVec3, Vec3};
use bevy_avalanche::compute::read_buffer_blocking;
use bevy_avalanche::mesher::cpu::{SurfaceVertex, mesh, window_origin};
use bevy_avalanche::mesher::field::{GridView, MesherUniform};
use bevy_avalanche::mesher::gpu::{GpuMesher, STATE_ACTIVE, STATE_DRAW, STATE_ORIGIN, STATE_TRIANGLES, STATE_WORDS};
use bevy_avalanche::mesher::tables::{EDGES, case_tables};
use bevy_avalanche::params::ActiveParams;
use bevy_avalanche::sim::cpu::CpuSim;
use bevy_avalanche::sim::gpu::GpuSim;
use bevy_avalanche::sim::layout::Particle;

use crate::common::{Rng, flat, gpu, grid, particle, uniform};

const MASS: f32 = 157.0;

fn mesher_uniform(dims: u32, voxel: f32, origin: Option<Vec3>, max_triangles: u32) -> MesherUniform {
    MesherUniform {
        fixed_origin: origin.unwrap_or_default(),
        voxel_size: voxel,
        dims: [dims; 3],
        follow: origin.is_none() as u32,
        iso: 0.5,
        mass_scale: 1.0 / MASS,
        radius_ref: 0.5,
        max_triangles,
    }
}

struct GpuSurface {
    vertices: Vec<SurfaceVertex>,
    state: Vec<u32>,
    /// The mesher's brick occupancy.
    bricks: Vec<u32>,
}

fn gpu_surface(particles: &[Particle], u: MesherUniform) -> GpuSurface {
    let g = gpu();
    let grid = grid(UVec3::splat(32));
    let n = particles.len().max(1) as u32;
    let mut sim = GpuSim::new(&g.device, grid, n).unwrap();
    sim.write_particles(&g.queue, 0, particles);
    sim.write_uniform(&g.device, &g.queue, &uniform(&ActiveParams::default(), &grid, &flat(4), particles.len() as u32), particles.len() as u32).unwrap();
    let mesher = GpuMesher::new(&g.device, &g.queue, &sim, &sim.sorted, u).unwrap();
    let mut encoder = g.device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        sim.encode_grid(&mut pass);
        mesher.encode(&mut pass, particles.len() as u32);
    }
    g.queue.submit([encoder.finish()]);
    let state: Vec<u32> = bytemuck::pod_collect_to_vec(&read_buffer_blocking(&g.device, &g.queue, &mesher.state, STATE_WORDS as u64 * 4).unwrap());
    let count = state[STATE_DRAW as usize] as u64;
    let vertices = bytemuck::pod_collect_to_vec(&read_buffer_blocking(&g.device, &g.queue, &mesher.vertices, count.max(1) * 32).unwrap());
    let bricks = bytemuck::pod_collect_to_vec(&read_buffer_blocking(&g.device, &g.queue, &mesher.bricks, u.num_bricks() as u64 * 4).unwrap());
    GpuSurface { vertices: vertices[..count as usize].to_vec(), state, bricks }
}

fn cpu_surface(particles: &[Particle], u: &MesherUniform) -> Vec<SurfaceVertex> {
    let mut cpu = CpuSim::new(grid(UVec3::splat(32)), particles.len() as u32);
    cpu.append(particles);
    cpu.build_grid();
    let view = GridView { grid: cpu.sort_grid, particles: cpu.sorted(), cell_start: &cpu.cell_start };
    mesh(u, &view)
}

fn assert_matches(particles: &[Particle], u: MesherUniform) -> Vec<SurfaceVertex> {
    let expected = cpu_surface(particles, &u);
    let got = gpu_surface(particles, u);
    assert_eq!(got.vertices.len(), expected.len(), "vertex count");
    for (i, (a, b)) in got.vertices.iter().zip(&expected).enumerate() {
        assert!(a.position.distance(b.position) < 1e-4, "vertex {i}: {} vs {}", a.position, b.position);
        assert!(a.normal.distance(b.normal) < 1e-3, "normal {i}: {} vs {}", a.normal, b.normal);
    }
    let origin = Vec3::from_array(std::array::from_fn(|k| f32::from_bits(got.state[STATE_ORIGIN + k])));
    assert_eq!(origin, window_origin(&u, particles), "window origin");
    expected
}

fn ball(centre: Vec3, radius: f32) -> Vec<Particle> {
    let mut out = Vec::new();
    let n = radius.ceil() as i32;
    for z in -n..=n {
        for y in -n..=n {
            for x in -n..=n {
                let p = Vec3::new(x as f32, y as f32, z as f32) * 0.99;
                if p.length() <= radius {
                    out.push(Particle::new(centre + p, Vec3::ZERO, 0.5, MASS));
                }
            }
        }
    }
    out
}

#[test]
fn case_tables_cut_exactly_the_crossing_edges() {
    let t = case_tables();
    assert_eq!(t.offsets.len(), 257);
    assert!(t.triangles(0).is_empty() && t.triangles(255).is_empty());
    for case in 0..=255u8 {
        let crossing: Vec<u32> = (0..12)
            .filter(|&e| {
                let (a, b) = EDGES[e as usize];
                (case >> a & 1) != (case >> b & 1)
            })
            .collect();
        let mut used: Vec<u32> = t.triangles(case).to_vec();
        used.sort();
        used.dedup();
        assert_eq!(used, crossing, "case {case}");
    }
    assert!(t.max_triangles() <= 8, "at most {} triangles per voxel", t.max_triangles());
}

#[test]
fn gpu_mesher_matches_the_cpu_reference() {
    // A ball of particles inside the window, following it.
    let v = assert_matches(&ball(Vec3::new(20.0, 20.0, 20.0), 3.2), mesher_uniform(24, 0.5, None, 1 << 16));
    assert!(v.len() > 300);
    // A slab, fixed window.
    let mut rng = Rng(4);
    let slab: Vec<Particle> =
        (0..600).map(|i| particle(Vec3::new((i % 30) as f32 * 0.98 + 2.0, 10.0 + rng.range(0.0, 0.02), (i / 30) as f32 * 0.98 + 2.0), Vec3::ZERO)).collect();
    assert!(!assert_matches(&slab, mesher_uniform(20, 1.0, Some(Vec3::new(0.0, 4.0, 0.0)), 1 << 16)).is_empty());
    // Nothing in the window.
    assert!(assert_matches(&slab, mesher_uniform(8, 1.0, Some(Vec3::splat(100.0)), 1 << 10)).is_empty());
    // A ball cut by the window's edge.
    assert!(!assert_matches(&ball(Vec3::new(10.0, 10.0, 10.0), 3.0), mesher_uniform(12, 0.5, Some(Vec3::new(10.0, 6.0, 6.0)), 1 << 16)).is_empty());
}

/// Two small balls in opposite corners of a large fixed window: the field is gathered only in the
/// bricks near them, most are skipped, every sample with a nonzero field (on the CPU, which
/// gathers everywhere) lies in a marked brick, and the surface equals the CPU's.
#[test]
fn the_field_is_gathered_only_in_bricks_near_particles() {
    let u = mesher_uniform(48, 0.5, Some(Vec3::splat(1.0)), 1 << 16);
    let mut particles = ball(Vec3::splat(4.0), 1.5);
    particles.extend(ball(Vec3::splat(21.5), 1.5));
    assert!(!assert_matches(&particles, u).is_empty());
    let got = gpu_surface(&particles, u);
    let marked = got.bricks.iter().filter(|&&b| b != 0).count();
    assert!(marked > 0 && marked * 8 < got.bricks.len(), "{marked} of {} bricks marked", got.bricks.len());
    let mut cpu = CpuSim::new(grid(UVec3::splat(32)), particles.len() as u32);
    cpu.append(&particles);
    cpu.build_grid();
    let view = GridView { grid: cpu.sort_grid, particles: cpu.sorted(), cell_start: &cpu.cell_start };
    let [dx, dy, dz] = u.sample_dims();
    let [bx, by, _] = u.brick_dims();
    let b = bevy_avalanche::compute::constants::MESHER_BRICK;
    for z in 0..dz {
        for y in 0..dy {
            for x in 0..dx {
                let f = view.field(&u, u.fixed_origin + Vec3::new(x as f32, y as f32, z as f32) * u.voxel_size);
                let brick = (x / b + y / b * bx + z / b * bx * by) as usize;
                assert!(f == 0.0 || got.bricks[brick] != 0, "sample ({x}, {y}, {z}) has field {f} in an unmarked brick");
            }
        }
    }
}

#[test]
fn triangle_capacity_clamps_the_draw_but_counts_everything() {
    let u = mesher_uniform(24, 0.5, None, 50);
    let surface = gpu_surface(&ball(Vec3::splat(20.0), 3.2), u);
    assert_eq!(surface.state[STATE_DRAW as usize], 150, "the draw never exceeds the buffer");
    assert!(surface.state[STATE_TRIANGLES] > 50 && surface.state[STATE_ACTIVE] > 0);
    assert_eq!(surface.vertices.len(), 150);
}

/// Radius at which one particle's field equals the iso level (bisection on the analytic field).
fn analytic_radius(u: &MesherUniform, h: f32) -> f32 {
    let f = |g: f32| {
        let q = g / h;
        u.mass_scale * MASS * u.radius_ref / g.max(0.1 * u.radius_ref) * (1.0 - q * q).powi(2)
    };
    let (mut lo, mut hi) = (0.05, h);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > u.iso { lo = mid } else { hi = mid }
    }
    lo
}

#[test]
fn single_particle_surface_is_its_closed_sphere() {
    let centre = Vec3::new(16.3, 16.1, 15.8);
    let u = mesher_uniform(40, 0.04, Some(centre - Vec3::splat(0.8)), 1 << 18);
    let vertices = assert_matches(&[Particle::new(centre, Vec3::ZERO, 0.5, MASS)], u);
    let r = analytic_radius(&u, 1.0);
    let (mut area, mut volume) = (0.0, 0.0);
    let mut edges: HashMap<([u32; 3], [u32; 3]), i32> = HashMap::new();
    let key = |v: &SurfaceVertex| v.position.truncate().to_array().map(f32::to_bits);
    for tri in vertices.chunks(3) {
        let [a, b, c] = [0, 1, 2].map(|k| tri[k].position.truncate() - centre);
        let n = (b - a).cross(c - a);
        area += 0.5 * n.length();
        volume += a.dot(b.cross(c)) / 6.0;
        assert!(n.dot(a + b + c) > 0.0, "counter-clockwise seen from outside");
        for (p, q) in [(0, 1), (1, 2), (2, 0)] {
            let (kp, kq) = (key(&tri[p]), key(&tri[q]));
            let (k, s) = if kp < kq { ((kp, kq), 1) } else { ((kq, kp), -1) };
            *edges.entry(k).or_default() += s;
        }
    }
    let (a_exact, v_exact) = (4.0 * std::f32::consts::PI * r * r, 4.0 / 3.0 * std::f32::consts::PI * r.powi(3));
    assert!((area - a_exact).abs() < 0.03 * a_exact, "area {area} vs {a_exact} (r = {r})");
    assert!((volume - v_exact).abs() < 0.03 * v_exact, "volume {volume} vs {v_exact}");
    assert!(edges.values().all(|&s| s == 0), "every edge is shared by two triangles of opposite winding");
}
