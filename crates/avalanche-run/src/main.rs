//! Runs an avalanche scenario without a window and writes its figures and maps.
//!
//! `cargo run -p avalanche-run -- assets/scenarios/incline.ron --out out/ [--cpu]`

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use avalanche_run::scenario::batch::{self, Probability};
use avalanche_run::scenario::run::INTERRUPTED;
use avalanche_run::scenario::{Backend, Checkpoints, LoadedScenario, Progress, RunOptions, Summary, checkpoint, run, write_outputs};
use clap::Parser;

#[derive(Parser)]
#[command(
    about = "Run an avalanche scenario headless: summary.json, report.md, and peak thickness, speed and pressure and deposit rasters (.asc, GeoTIFF, PNG)"
)]
struct Args {
    /// The scenario file (RON), or a folder of them (a batch).
    #[arg(required_unless_present = "bench")]
    scenario: Option<PathBuf>,
    /// Run only shard i of n of the batch (1 ≤ i ≤ n): every n-th run from the i-th, into the
    /// same folders the whole batch would use; `merge` the folders afterwards.
    #[arg(long, value_parser = batch::parse_shard)]
    shard: Option<(usize, usize)>,
    /// Output folder [default: out, or the --resume folder].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write a checkpoint (atomically, with a checksum) into `<out>/checkpoints` after every
    /// SECONDS of wall time and when interrupted, so that --resume can continue the run.
    #[arg(long, value_name = "SECONDS", value_parser = parse_interval)]
    checkpoint_every: Option<std::time::Duration>,
    /// Continue the run (or batch) whose outputs and checkpoints are in DIR from its last good
    /// checkpoint; give the same scenario. It keeps checkpointing at --checkpoint-every.
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// Simulate on the CPU oracle instead of the GPU.
    #[arg(long)]
    cpu: bool,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
    /// Benchmark instead: a dense flow of 16 K, 128 K, 512 K and 1 M particles on the GPU and
    /// the CPU oracle; a table, and the same as JSON in `<out>/bench.json`.
    #[arg(long)]
    bench: bool,
    /// With --bench: particle counts, comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = [16_384u32, 131_072, 524_288, 1_048_576])]
    sizes: Vec<u32>,
}

fn parse_interval(s: &str) -> Result<std::time::Duration, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(std::time::Duration::from_secs_f64(v)),
        _ => Err(format!("{s:?} is not a positive number of seconds")),
    }
}

/// `avalanche-run merge`: run folders (or folders of them) into one table and probability maps.
#[derive(Parser)]
#[command(name = "avalanche-run merge", about = "Merge batch run folders into summary.csv and probability maps")]
struct MergeArgs {
    /// Run folders, or folders holding them.
    #[arg(required = true)]
    folders: Vec<PathBuf>,
    #[arg(long, default_value = "merged")]
    out: PathBuf,
    /// Peak pressure (kPa) a cell must exceed to count in `probability_pressure`.
    #[arg(long, default_value_t = 1.0)]
    pressure: f32,
    /// Peak flow thickness (m) a cell must exceed to count in `probability_thickness`.
    #[arg(long, default_value_t = 0.1)]
    thickness: f32,
}

fn merge(args: MergeArgs) -> ExitCode {
    let p = Probability { pressure_kpa: args.pressure, thickness_m: args.thickness };
    match batch::run_folders(&args.folders).and_then(|f| batch::merge(&f, &args.out, p)) {
        Ok(n) => {
            println!("merged {n} runs into {}", args.out.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn print_summary(s: &Summary) {
    println!(
        "{} particles: {} deposited, {} moving, {} removed; t = {:.2} s ({})",
        s.particles_released,
        s.deposited,
        s.moving,
        s.removed_outside + s.removed_non_finite,
        s.simulated_time_s,
        s.stop_reason
    );
    if let Some(r) = &s.thalweg_runout {
        println!(
            "runout {:.1} m along the path ({:?} > {}), drop {:.1} m, travel angle α {:.2}°",
            r.runout_s_m, r.measure, r.threshold, r.drop_m, r.travel_angle_deg
        );
    } else if let Some(r) = &s.fall_line_runout {
        println!("runout {:.1} m along the fall line, drop {:.1} m, travel angle {:.2}°", r.distance_m, r.drop_m, r.travel_angle_deg);
    }
    for w in &s.warnings {
        eprintln!("warning: {w}");
    }
}

fn main() -> ExitCode {
    if std::env::args().nth(1).as_deref() == Some("merge") {
        return merge(MergeArgs::parse_from(std::env::args().skip(1)));
    }
    let args = Args::parse();
    let out = args.out.clone().or_else(|| args.resume.clone()).unwrap_or_else(|| PathBuf::from("out"));
    if args.bench {
        return match avalanche_run::bench::run_bench(
            &args.sizes,
            2.0,
            avalanche_run::bench::Paths { gpu: true, cpu: true, gpu_staging: None, cpu_pairs: true, cpu_substeps: None },
            bevy_avalanche::params::SnowPreset::DRY_ICY,
        ) {
            Ok(rows) => {
                print!("{}", avalanche_run::bench::table(&rows));
                print!("{}", avalanche_run::bench::traffic_table(&rows));
                let json = serde_json::to_string_pretty(&rows).expect("rows serialise");
                match std::fs::create_dir_all(&out).and_then(|_| avalanche_run::atomic::write(&out.join("bench.json"), json)) {
                    Ok(()) => ExitCode::SUCCESS,
                    Err(e) => {
                        eprintln!("error: writing bench.json: {e}");
                        ExitCode::FAILURE
                    }
                }
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        };
    }
    let scenario = args.scenario.expect("clap requires it without --bench");
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed));
    let checkpoints = (args.checkpoint_every.is_some() || args.resume.is_some()).then(|| Checkpoints {
        dir: Checkpoints::dir_for(args.resume.as_ref().unwrap_or(&out)),
        every: args.checkpoint_every,
        resume: args.resume.is_some(),
    });
    let opts = RunOptions {
        backend: if args.cpu { Backend::Cpu } else { Backend::Gpu },
        progress: if args.quiet { Progress::Quiet } else { Progress::Auto },
        stop,
        checkpoints,
    };
    let jobs = match batch::jobs(&scenario) {
        Ok(jobs) => jobs,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    // One scenario as written: its outputs in `out` itself.
    if jobs.len() == 1 && jobs[0].variation.is_none() && !scenario.is_dir() && args.shard.is_none() {
        let result = LoadedScenario::from_scenario(jobs[0].scenario.clone(), &scenario).and_then(|l| {
            let r = run(&l, &opts)?;
            write_outputs(&out, &l, &r)?;
            if let Some(c) = &opts.checkpoints {
                checkpoint::finish(c, r.summary.stop_reason == INTERRUPTED);
            }
            Ok(r.summary)
        });
        return match result {
            Ok(s) => {
                print_summary(&s);
                println!("wrote {}", out.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        };
    }
    let out = match &args.resume {
        Some(resume) => match batch::resume_folder(resume, args.out.as_deref()) {
            Ok(folder) => folder,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        },
        None => out,
    };
    let total = jobs.len();
    let mine = match args.shard {
        Some(s) => batch::shard(jobs, s),
        None => jobs,
    };
    let result = batch::run_jobs(&mine, &out, &opts).and_then(|folders| match args.shard {
        Some(_) => Ok(folders.len()),
        None => batch::merge(&folders, &out, Probability::default()),
    });
    match result {
        Ok(n) => {
            match args.shard {
                Some((i, k)) => {
                    println!("shard {i}/{k}: {n} of the batch's {total} runs in {}; merge the folders when every shard is done", out.display())
                }
                None => println!("{n} runs in {}: summary.csv and probability maps", out.display()),
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
