//! Marching cubes: generated case tables, the GPU mesher against the CPU reference, and the
//! surface of a single particle against its analytic sphere.

use std::collections::HashMap;

use bevy::math::{UVec3, Vec3};
use bevy_avalanche::compute::constants::FIELD_COUNTS;
use bevy_avalanche::compute::read_buffer_blocking;
use bevy_avalanche::mesher::cpu::{SurfaceVertex, mesh, window_origin};
use bevy_avalanche::mesher::field::{GridView, MesherUniform};
use bevy_avalanche::mesher::gpu::{
    BRICK_ARGS_LISTED, BRICK_NEAR, BRICK_WAS_NEAR, GpuMesher, MESHER_BRICK, STATE_ACTIVE, STATE_DRAW, STATE_ORIGIN, STATE_TRIANGLES, STATE_WORDS,
};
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
    /// The field at every sample, x fastest.
    field: Vec<f32>,
    /// Bricks the per-brick passes ran on.
    listed: u32,
}

fn gpu_surface(particles: &[Particle], u: MesherUniform) -> GpuSurface {
    gpu_frames(&[particles], u)
}

/// The surface after one frame for each set of particles, all meshed by the same mesher.
fn gpu_frames(frames: &[&[Particle]], u: MesherUniform) -> GpuSurface {
    let g = gpu();
    let grid = grid(UVec3::splat(32));
    let n = frames.iter().map(|f| f.len()).max().unwrap_or(0).max(1) as u32;
    let mut sim = GpuSim::new(&g.device, grid, n).unwrap();
    let mesher = GpuMesher::new(&g.device, &g.queue, &sim, &sim.sorted, u).unwrap();
    for particles in frames {
        let n = particles.len() as u32;
        sim.write_particles(&g.queue, 0, particles);
        sim.write_uniform(&g.device, &g.queue, &uniform(&ActiveParams::default(), &grid, &flat(4), n), n).unwrap();
        let mut encoder = g.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            sim.encode_grid(&mut pass);
            mesher.encode(&mut pass, n);
        }
        g.queue.submit([encoder.finish()]);
    }
    let read = |buffer: &wgpu::Buffer, bytes: u64| read_buffer_blocking(&g.device, &g.queue, buffer, bytes).unwrap();
    let state: Vec<u32> = bytemuck::pod_collect_to_vec(&read(&mesher.state, STATE_WORDS as u64 * 4));
    let count = state[STATE_DRAW as usize] as u64;
    let vertices: Vec<SurfaceVertex> = bytemuck::pod_collect_to_vec(&read(&mesher.vertices, count.max(1) * 32));
    let bricks = bytemuck::pod_collect_to_vec(&read(&mesher.bricks, u.num_bricks() as u64 * 4));
    let field = bytemuck::pod_collect_to_vec(&read(&mesher.field, u.num_samples() as u64 * 4));
    let listed = bytemuck::pod_collect_to_vec::<u8, u32>(&read(&mesher.brick_args, 16))[BRICK_ARGS_LISTED];
    GpuSurface { vertices: vertices[..count as usize].to_vec(), state, bricks, field, listed }
}

fn cpu_surface(particles: &[Particle], u: &MesherUniform) -> Vec<SurfaceVertex> {
    let mut cpu = CpuSim::new(grid(UVec3::splat(32)), particles.len() as u32);
    cpu.append(particles);
    cpu.build_grid();
    let view = GridView { grid: cpu.sort_grid, particles: cpu.sorted(), cell_start: &cpu.cell_start };
    mesh(u, &view)
}

fn assert_matches(particles: &[Particle], u: MesherUniform) -> Vec<SurfaceVertex> {
    assert_surface(&gpu_surface(particles, u), particles, &u)
}

/// The GPU's surface equals the CPU's for `particles`, vertex by vertex in order.
fn assert_surface(got: &GpuSurface, particles: &[Particle], u: &MesherUniform) -> Vec<SurfaceVertex> {
    let expected = cpu_surface(particles, u);
    assert_eq!(got.vertices.len(), expected.len(), "vertex count");
    for (i, (a, b)) in got.vertices.iter().zip(&expected).enumerate() {
        assert!(a.position.distance(b.position) < 1e-4, "vertex {i}: {} vs {}", a.position, b.position);
        assert!(a.normal.distance(b.normal) < 1e-3, "normal {i}: {} vs {}", a.normal, b.normal);
    }
    let origin = Vec3::from_array(std::array::from_fn(|k| f32::from_bits(got.state[STATE_ORIGIN + k])));
    assert_eq!(origin, window_origin(u, particles), "window origin");
    expected
}

/// The CPU's field at every sample of a fixed window, x fastest.
fn cpu_field(particles: &[Particle], u: &MesherUniform) -> Vec<f32> {
    let mut cpu = CpuSim::new(grid(UVec3::splat(32)), particles.len() as u32);
    cpu.append(particles);
    cpu.build_grid();
    let view = GridView { grid: cpu.sort_grid, particles: cpu.sorted(), cell_start: &cpu.cell_start };
    bevy_avalanche::mesher::cpu::sample_field(u, &view, u.fixed_origin)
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

/// Two small balls in opposite corners of a large fixed window: the field is made only in the
/// bricks near them, most are skipped, every sample with a nonzero field (on the CPU, which
/// gathers everywhere) lies in a marked brick, and the surface equals the CPU's.
#[test]
fn the_field_is_made_only_in_bricks_near_particles() {
    let u = mesher_uniform(48, 0.5, Some(Vec3::splat(1.0)), 1 << 16);
    let mut particles = ball(Vec3::splat(4.0), 1.5);
    particles.extend(ball(Vec3::splat(21.5), 1.5));
    let got = gpu_surface(&particles, u);
    assert!(!assert_surface(&got, &particles, &u).is_empty());
    let near = got.bricks.iter().filter(|&&b| b & BRICK_NEAR != 0).count();
    assert!(near > 0 && near * 8 < got.bricks.len(), "{near} of {} bricks marked", got.bricks.len());
    // The per-brick passes run on those bricks and the ones beside them, not on the window.
    let listed = got.listed as usize;
    assert!(listed >= near && listed * 4 < got.bricks.len(), "{listed} of {} bricks listed", got.bricks.len());
    let [sx, sy, _] = u.sample_dims();
    let [bx, by, _] = u.brick_dims();
    let b = MESHER_BRICK;
    for (i, f) in cpu_field(&particles, &u).into_iter().enumerate() {
        let (x, y, z) = (i as u32 % sx, i as u32 / sx % sy, i as u32 / (sx * sy));
        let brick = (x / b + y / b * bx + z / b * bx * by) as usize;
        assert!(f == 0.0 || got.bricks[brick] & BRICK_NEAR != 0, "sample ({x}, {y}, {z}) has field {f} in an unmarked brick");
    }
}

/// Snow that moves across the window leaves no field behind: the second frame's field is zero
/// wherever the CPU's is (the first frame's bricks were cleared, not skipped), and its surface
/// is the CPU's for the second frame alone.
#[test]
fn snow_that_moves_leaves_no_field_behind() {
    let u = mesher_uniform(48, 0.5, Some(Vec3::splat(1.0)), 1 << 16);
    let (before, after) = (ball(Vec3::splat(4.0), 1.5), ball(Vec3::new(20.0, 5.0, 18.0), 1.5));
    let got = gpu_frames(&[&before, &after], u);
    assert!(!assert_surface(&got, &after, &u).is_empty());
    let expected = cpu_field(&after, &u);
    let left = got.bricks.iter().filter(|&&b| b == BRICK_WAS_NEAR).count();
    assert!(left > 0, "the first frame's bricks are marked as left");
    for (i, (&f, &e)) in got.field.iter().zip(&expected).enumerate() {
        assert!(e != 0.0 || f == 0.0, "sample {i}: field {f} left behind");
    }
    let worst = got.field.iter().zip(&expected).map(|(f, e)| (f - e).abs()).fold(0.0, f32::max);
    assert!(worst <= 4.0 / FIELD_COUNTS, "the field made as the CPU's, to {worst}");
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
