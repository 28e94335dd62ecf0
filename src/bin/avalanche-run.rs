//! Runs an avalanche scenario without a window and writes its figures and maps.
//!
//! `cargo run --bin avalanche-run -- assets/scenarios/incline.ron --out out/ [--cpu]`

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use bevy_avalanche::scenario::{Backend, LoadedScenario, Progress, RunOptions, run, write_outputs};
use clap::Parser;

#[derive(Parser)]
#[command(about = "Run an avalanche scenario headless: summary.json, deposit and peak-speed grids and maps")]
struct Args {
    /// The scenario file (RON).
    scenario: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Simulate on the CPU oracle instead of the GPU.
    #[arg(long)]
    cpu: bool,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed));
    let result = LoadedScenario::load(&args.scenario).and_then(|l| {
        let opts = RunOptions {
            backend: if args.cpu { Backend::Cpu } else { Backend::Gpu },
            progress: if args.quiet { Progress::Quiet } else { Progress::Auto },
            stop,
        };
        let r = run(&l, &opts)?;
        write_outputs(&args.out, &l, &r)?;
        Ok(r.summary)
    });
    match result {
        Ok(s) => {
            println!(
                "{} particles: {} deposited, {} moving, {} removed; t = {:.2} s ({})",
                s.particles_released,
                s.deposited,
                s.moving,
                s.removed_outside + s.removed_non_finite,
                s.simulated_time_s,
                s.stop_reason
            );
            if let Some(r) = &s.runout {
                println!("runout {:.1} m along the fall line, drop {:.1} m, travel angle {:.2}°", r.distance_m, r.drop_m, r.travel_angle_deg);
            }
            println!("wrote {}", args.out.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
