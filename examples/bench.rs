//! Throughput of the GPU pipeline and the CPU oracle on a dense, touching bed flowing down a 20°
//! slope (12 contacts per particle at the start), for several particle counts.
//!
//! `cargo run --example bench -- --sizes 16384,131072,524288 [--json] [--slates 232] [--baking 4096]`
//! (the same as `cargo run -p avalanche-run -- --bench`).

use avalanche_run::bench::{Paths, run_baking_bench, run_bench, run_coupling_bench, table, traffic_table};
use bevy_avalanche::params::SnowPreset;
use clap::Parser;

#[derive(Parser)]
struct Args {
    /// Particle counts, comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = [16_384u32, 131_072, 524_288])]
    sizes: Vec<u32>,
    /// Seconds to spend timing each path, size and phase.
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Skip the CPU oracle.
    #[arg(long)]
    no_cpu: bool,
    /// Skip the GPU path (for timing the CPU path alone, as against LAMMPS).
    #[arg(long)]
    no_gpu: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Also time the substep with this many ice slates lying on the bed (the coupling's cost).
    #[arg(long)]
    slates: Option<u32>,
    /// The paper's contact law instead of the granular one.
    #[arg(long)]
    paper: bool,
    /// Also time frames with slabs of this many particles: one alone, and beside nine earlier
    /// ones baked into the deposit or resting as particles (what baking saves).
    #[arg(long)]
    baking: Option<u32>,
    /// Whether the GPU step stages its tiles' candidates in workgroup memory (default: unless
    /// the adapter is a CPU, as an app's).
    #[arg(long)]
    staging: Option<bool>,
    /// Whether the CPU path evaluates each contact pair's force once, for both particles, where
    /// the law allows (the default), or every particle its own.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pairs: bool,
    /// Time exactly this many CPU substeps from the bed, after the untimed one, instead of about
    /// `seconds` (for instruction counts: run twice under callgrind with two counts and take the
    /// difference, which leaves out setting up).
    #[arg(long)]
    cpu_substeps: Option<u32>,
}

fn main() {
    let args = Args::parse();
    let preset = if args.paper { SnowPreset::PAPER } else { SnowPreset::DRY_ICY };
    let rows = match run_bench(
        &args.sizes,
        args.seconds,
        Paths { gpu: !args.no_gpu, cpu: !args.no_cpu, gpu_staging: args.staging, cpu_pairs: args.pairs, cpu_substeps: args.cpu_substeps },
        preset,
    ) {
        Ok(rows) => rows,
        Err(err) => {
            eprintln!("benchmark: {err}");
            std::process::exit(1);
        }
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows).unwrap());
    } else {
        println!("{} · CPU oracle on {} threads · Mps/s = million particle-steps per second", rows[0].adapter, rayon::current_num_threads());
        print!("{}", table(&rows));
        let staging = if rows[0].gpu_staging { "staging its candidates" } else { "not staging" };
        println!("GPU substep traffic, the step {staging}, bytes read/written per particle-step (every storage load and store, before caches):");
        print!("{}", traffic_table(&rows));
        if !args.paper {
            println!("granular contact history: {} B/particle more on the GPU", bevy_avalanche::sim::gpu::history_bytes_per_particle());
        }
    }
    if let Some(slab) = args.baking {
        let r = run_baking_bench(slab, args.seconds, !args.no_cpu).expect("baking benchmark");
        let show = |ms: [f64; 3]| {
            format!("{:.2} ms alone, {:.2} ms beside 9 baked ({:.2}×), {:.2} ms beside 9 resting ({:.2}×)", ms[0], ms[1], ms[1] / ms[0], ms[2], ms[2] / ms[0])
        };
        println!("frames of {} substeps with a {slab}-particle slab moving: GPU {}", r.substeps_per_frame, show(r.gpu_ms));
        if let Some(cpu) = r.cpu_ms {
            println!("  CPU {}", show(cpu));
        }
    }
    if let Some(slates) = args.slates {
        for &n in &args.sizes {
            let r = run_coupling_bench(n, slates, args.seconds).expect("coupling benchmark");
            println!(
                "{n} particles, {slates} slates on the bed ({} particles in a column with a slate): GPU substep {:.2} ms without, {:.2} ms with slates ({:.3}×)",
                r.particles_near_slates,
                r.without.ms_per_step,
                r.with.ms_per_step,
                r.with.ms_per_step / r.without.ms_per_step
            );
        }
    }
}
