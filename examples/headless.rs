//! Runs the avalanche with no window on the GPU path (or `--cpu`), then prints statistics and
//! particle-steps per second.
//!
//! `cargo run --example headless -- --frames 200 --substeps 4`

use std::time::Instant;

use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
use avalanche_examples::spawn_demo_slope;
use bevy::prelude::*;
use bevy_avalanche::prelude::*;
use clap::Parser;

#[derive(Parser)]
struct Args {
    /// Frames to run.
    #[arg(long, default_value_t = 120)]
    frames: u32,
    /// Fixed substeps per frame.
    #[arg(long, default_value_t = 4)]
    substeps: u32,
    /// Half the release zone's width (m); its length is a third of that.
    #[arg(long, default_value_t = 30.0)]
    half_width: f32,
    /// Release depth (m).
    #[arg(long, default_value_t = 3.0)]
    depth: f32,
    /// Simulate on the CPU oracle instead of the GPU.
    #[arg(long)]
    cpu: bool,
}

fn main() {
    let args = Args::parse();
    let mut app = App::new();
    app.add_plugins((headless_plugins(), AvalanchePlugins));
    let backend = if args.cpu { BackendChoice::Cpu } else { BackendChoice::Auto };
    app.insert_resource(SimConfig { backend, ..default() });
    app.insert_resource(SimReadback { enabled: true, interval: 10 });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(args.substeps);
    let half = Vec2::new(args.half_width, args.half_width / 3.0);
    let depth = args.depth;
    app.add_systems(Startup, move |mut commands: Commands, mut maps: ResMut<Assets<Heightmap>>| {
        spawn_demo_slope(&mut commands, &mut maps, ProceduralMountain::default(), half, depth);
    });
    finish_for_manual_updates(&mut app);

    let start = Instant::now();
    for frame in 1..=args.frames {
        app.update();
        if frame % (args.frames / 6).max(1) == 0 {
            print_stats(app.world().resource::<SimStats>());
        }
    }
    // Let the last readback of all substeps arrive (the clock is paused meanwhile).
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().paused = true;
    let total = app.world().resource::<SimStats>().substeps;
    app.insert_resource(SimReadback { enabled: true, interval: 1 });
    for _ in 0..20 {
        if app.world().resource::<ParticleSnapshot>().substeps == total {
            break;
        }
        app.update();
    }
    let elapsed = start.elapsed().as_secs_f64();
    let stats = app.world().resource::<SimStats>();
    print_stats(stats);
    let steps = stats.slots as f64 * total as f64;
    println!(
        "{:?}: {} slots × {} substeps in {:.2} s = {:.3} M particle-steps/s (wall clock, whole app)",
        stats.backend,
        stats.slots,
        total,
        elapsed,
        steps / elapsed / 1e6
    );
}

fn print_stats(s: &SimStats) {
    println!(
        "t = {:6.2} s  live {:7}  removed {:5}  centroid ({:6.1}, {:5.1}, {:6.1})  mean |v| {:5.2} m/s  max {:5.2}  KE {:.3e} J",
        s.sim_time,
        s.live,
        s.removed_outside + s.removed_non_finite,
        s.centroid.x,
        s.centroid.y,
        s.centroid.z,
        s.mean_speed,
        s.max_speed,
        s.kinetic_energy
    );
}
