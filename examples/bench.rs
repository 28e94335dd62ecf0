//! Throughput of the GPU pipeline and the CPU oracle on a dense, touching bed flowing down a 20°
//! slope (12 contacts per particle at the start), for several particle counts.
//!
//! `cargo run --example bench -- --sizes 16384,131072,524288 [--json]`
//! (the same as `cargo run --bin avalanche-run -- --bench`).

use bevy_avalanche::bench::{run_bench, table};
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
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

fn main() {
    let args = Args::parse();
    let rows = run_bench(&args.sizes, args.seconds, !args.no_cpu).expect("benchmark");
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows).unwrap());
    } else {
        println!("{} · CPU oracle on {} threads · Mps/s = million particle-steps per second", rows[0].adapter, rayon::current_num_threads());
        print!("{}", table(&rows));
    }
}
