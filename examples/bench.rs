//! Throughput of the GPU pipeline and the CPU oracle on a dense, touching bed flowing down a 20°
//! slope (12 contacts per particle at the start), for several particle counts.
//!
//! `cargo run --example bench -- --sizes 16384,131072,524288 [--json]`

use std::time::Instant;

use bevy::math::UVec3;
use bevy_avalanche::demo::dense_bed;
use bevy_avalanche::params::ActiveParams;
use bevy_avalanche::sim::build_uniform;
use bevy_avalanche::sim::cpu::CpuSim;
use bevy_avalanche::compute::headless_device;
use bevy_avalanche::sim::gpu::{GpuSim, bytes_per_particle};
use bevy_avalanche::sim::grid::SimGrid;
use bevy_avalanche::terrain::TerrainPlanes;
use clap::Parser;

#[derive(Parser)]
struct Args {
    /// Particle counts, comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = [16_384u32, 131_072, 524_288])]
    sizes: Vec<u32>,
    /// Seconds to spend timing each path and size (after a warm-up step).
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Skip the CPU oracle.
    #[arg(long)]
    no_cpu: bool,
    /// Print one JSON object per line instead of a table.
    #[arg(long)]
    json: bool,
}

/// A wrapped grid of 2r cells covering about 4 cells per particle.
fn grid_for(n: u32) -> SimGrid {
    let xz = ((n as f32 * 4.0 / 32.0).sqrt() as u32).next_power_of_two().clamp(16, 1024);
    SimGrid { dims: UVec3::new(xz, 32, xz), cell_size: 1.0 }
}

/// Runs `step(k)` (k substeps, blocking) until `seconds` pass; returns seconds per substep.
fn time_per_step(seconds: f64, mut step: impl FnMut(u32)) -> f64 {
    step(1);
    let t = Instant::now();
    step(1);
    let one = t.elapsed().as_secs_f64().max(1e-6);
    let k = ((seconds / one) as u32).clamp(1, 2000);
    let t = Instant::now();
    step(k);
    t.elapsed().as_secs_f64() / k as f64
}

fn main() {
    let args = Args::parse();
    let (device, queue, info) = headless_device().expect("GPU adapter");
    if !args.json {
        println!("GPU: {} ({:?}); CPU oracle on {} threads", info.name, info.backend, rayon::current_num_threads());
        println!("{:>9} | {:>16} {:>10} | {:>16} {:>10} | {:>10} | {:>11}", "particles", "GPU Mpart-steps/s", "ms/step", "CPU Mpart-steps/s", "ms/step", "GPU/CPU", "GPU B/part");
    }
    for &n in &args.sizes {
        let (map, particles) = dense_bed(n, 0.5, 20.0);
        let planes = TerrainPlanes::from_heightmap(&map, 1);
        let grid = grid_for(n);
        let u = build_uniform(&ActiveParams::default(), &grid, &planes, n);

        let mut sim = GpuSim::new(&device, grid, n).expect("GpuSim");
        sim.upload_terrain(&device, &planes).expect("terrain");
        sim.write_particles(&queue, 0, &particles);
        sim.write_uniform(&queue, &u, n);
        let gpu = time_per_step(args.seconds, |k| {
            let mut encoder = device.create_command_encoder(&Default::default());
            sim.encode_substeps(&mut encoder, k);
            queue.submit([encoder.finish()]);
            device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
        });
        let cpu = (!args.no_cpu).then(|| {
            let mut cpu = CpuSim::new(grid, n);
            cpu.append(&particles);
            time_per_step(args.seconds, |k| (0..k).for_each(|_| cpu.step(&u, &planes)))
        });
        let bytes = bytes_per_particle() as f64 + grid.num_cells() as f64 * 8.0 / n as f64;
        let rate = |s: f64| n as f64 / s / 1e6;
        if args.json {
            let cpu_json = cpu.map_or("null".to_string(), |c| format!("{{\"mparticle_steps_per_s\":{:.4},\"ms_per_step\":{:.4}}}", rate(c), c * 1e3));
            println!(
                "{{\"particles\":{n},\"adapter\":\"{}\",\"gpu\":{{\"mparticle_steps_per_s\":{:.4},\"ms_per_step\":{:.4}}},\"cpu\":{cpu_json},\"gpu_bytes_per_particle\":{bytes:.1}}}",
                info.name,
                rate(gpu),
                gpu * 1e3
            );
        } else {
            let (cr, cm, ratio) = cpu.map_or(("-".into(), "-".into(), "-".into()), |c| (format!("{:.3}", rate(c)), format!("{:.2}", c * 1e3), format!("{:.2}", c / gpu)));
            println!("{n:>9} | {:>16.3} {:>10.2} | {cr:>16} {cm:>10} | {ratio:>10} | {bytes:>11.1}", rate(gpu), gpu * 1e3);
        }
    }
}
