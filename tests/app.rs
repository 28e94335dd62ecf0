//! The plugin in real apps: the CPU fallback without a renderer, and the GPU path on lavapipe.

use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
use bevy::prelude::*;
use bevy_avalanche::params::ActiveParams;
use bevy_avalanche::prelude::*;
use bevy_avalanche::sim::build_uniform;
use bevy_avalanche::sim::cpu::CpuSim;

fn scene(app: &mut App, substeps: u32) {
    let map = Heightmap::inclined(96, 1.0, 35f32.to_radians());
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(map);
    app.world_mut().spawn(AvalancheTerrain::new(handle));
    app.world_mut().spawn(ReleaseZone::rect(Vec2::new(30.0, 48.0), Vec2::new(6.0, 6.0), 2.0));
    app.insert_resource(SimConfig { capacity: 4096, grid_dims: UVec3::new(64, 32, 64), ..default() });
    app.insert_resource(SimReadback { enabled: true, interval: 1 });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(substeps);
}

#[test]
fn without_a_renderer_the_cpu_path_simulates() {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), AvalanchePlugins));
    scene(&mut app, 5);
    app.update();
    let start = app.world().resource::<SimStats>().centroid;
    for _ in 1..30 {
        app.update();
    }
    let stats = app.world().resource::<SimStats>().clone();
    assert_eq!(stats.backend, SimBackend::Cpu, "no compute: CPU fallback");
    assert!(stats.live > 250, "{} live", stats.live);
    assert_eq!(stats.substeps, 5 * 30, "every frame stepped");
    assert!(stats.mean_speed > 1.0 && stats.centroid.x > start.x + 0.25, "{start} -> {stats:?}");
    // Pause, single step, reset.
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().paused = true;
    app.update();
    assert_eq!(app.world().resource::<SimStats>().substeps, stats.substeps);
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().single_step();
    app.update();
    assert_eq!(app.world().resource::<SimStats>().substeps, stats.substeps + 1);
    app.world_mut().write_message(ResetAvalanche);
    app.update();
    let after = app.world().resource::<SimStats>();
    assert_eq!(after.live, stats.slots, "reset re-releases the zone");
}

#[test]
fn gpu_path_runs_in_a_headless_app_and_matches_the_oracle() {
    let mut app = App::new();
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins));
    scene(&mut app, 4);
    gpu_matches_the_oracle(app);
}

/// The simulation alone, without terrain meshing, coupling, surface or drawing: the terrain's
/// collision planes are given as a resource.
#[test]
fn the_core_and_simulation_plugins_alone_simulate_on_the_gpu() {
    use bevy_avalanche::AvalancheCorePlugin;
    use bevy_avalanche::sim::ParticleSimPlugin;
    let mut app = App::new();
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalancheCorePlugin, ParticleSimPlugin));
    app.insert_resource(TerrainPlanes::from_heightmap(&Heightmap::inclined(96, 1.0, 35f32.to_radians()), 1));
    app.world_mut().spawn(ReleaseZone::rect(Vec2::new(30.0, 48.0), Vec2::new(6.0, 6.0), 2.0));
    app.insert_resource(SimConfig { capacity: 4096, grid_dims: UVec3::new(64, 32, 64), ..default() });
    app.insert_resource(SimReadback { enabled: true, interval: 1 });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(4);
    gpu_matches_the_oracle(app);
}

/// Runs `app` until two readbacks 60 substeps apart arrive, then replays those substeps on the
/// CPU oracle from the first: the same centroid and kinetic energy, and the snow flowed downhill.
fn gpu_matches_the_oracle(mut app: App) {
    finish_for_manual_updates(&mut app);
    let mut initial: Option<ParticleSnapshot> = None;
    let mut last = None;
    for _ in 0..60 {
        app.update();
        let snapshot = app.world().resource::<ParticleSnapshot>();
        match &initial {
            None if !snapshot.particles.is_empty() => initial = Some(snapshot.clone()),
            Some(first) if snapshot.substeps >= first.substeps + 60 => {
                last = Some(snapshot.clone());
                break;
            }
            _ => {}
        }
    }
    let stats = app.world().resource::<SimStats>().clone();
    assert_eq!(stats.backend, SimBackend::Gpu);
    let (first, last) = (initial.expect("a readback arrived"), last.expect("a readback 60 substeps later"));
    assert!(stats.live > 250 && stats.live == stats.slots, "{stats:?}");
    // Replay the same substeps on the CPU oracle from the first snapshot.
    let planes = app.world().resource::<TerrainPlanes>().clone();
    let config = *app.world().resource::<SimConfig>();
    let active = *app.world().resource::<ActiveParams>();
    let mut cpu = CpuSim::new(config.grid(), config.capacity);
    cpu.append(&first.particles);
    let u = build_uniform(&active, &config.grid(), &planes, cpu.particles.len() as u32);
    for _ in first.substeps..last.substeps {
        cpu.step(&u, &planes);
    }
    let mut expected = SimStats::default();
    expected.measure(&cpu.particles, cpu.counters);
    let mut got = SimStats::default();
    got.measure(&last.particles, Default::default());
    let mut before = SimStats::default();
    before.measure(&first.particles, Default::default());
    assert!(got.centroid.distance(expected.centroid) < 1e-3, "{} vs {}", got.centroid, expected.centroid);
    assert!((got.kinetic_energy - expected.kinetic_energy).abs() < 1e-3 * expected.kinetic_energy.max(1.0));
    assert!(got.centroid.x > before.centroid.x + 0.05, "flows downhill: {} -> {}", before.centroid, got.centroid);
}

#[test]
fn real_time_clock_runs_fixed_substeps_paused_faster_and_capped() {
    use bevy::time::TimeUpdateStrategy;
    use bevy_avalanche::AvalancheCorePlugin;
    use std::time::Duration;
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AvalancheCorePlugin));
    app.insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_millis(20)));
    let dt = app.world().resource::<ActiveParams>().stable_dt();
    let run = |app: &mut App, frames: u32| {
        let mut total = 0;
        for _ in 0..frames {
            app.update();
            total += app.world().resource::<Time<AvalancheSim>>().context().substeps();
        }
        total
    };
    let warm_up = run(&mut app, 2);
    let steps = run(&mut app, 50);
    let expected = 50.0 * 0.02 / dt;
    assert!((steps as f32 - expected).abs() <= 1.0, "{steps} substeps for 1 s of frames, expected {expected}");
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().speed = 2.0;
    let fast = run(&mut app, 50);
    assert!((fast as f32 - 2.0 * expected).abs() <= 1.0, "double speed: {fast}");
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().paused = true;
    assert_eq!(run(&mut app, 10), 0, "paused");
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().paused = false;
    app.world_mut().resource_mut::<bevy_avalanche::params::SimSettings>().max_substeps_per_frame = 2;
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().speed = 16.0;
    assert_eq!(run(&mut app, 5), 10, "capped at 2 per frame");
    assert!(app.world().resource::<Time<AvalancheSim>>().context().capped_frames >= 5);
    let elapsed = app.world().resource::<Time<AvalancheSim>>().elapsed_secs();
    let substeps = warm_up + steps + fast + 10;
    assert!((elapsed - substeps as f32 * dt).abs() < 1e-3, "sim time {elapsed} for {substeps} substeps");
}

/// The avalanche example's terrain and release (examples/avalanche.rs), on the CPU path with the
/// default (granular, dry) coefficients: the snow flows down and comes to rest on the mountain —
/// mean speed under 1 mm/s and every particle under 1 cm/s within 45 s.
#[test]
fn the_avalanche_scene_comes_to_rest() {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), AvalanchePlugins));
    let mountain = ProceduralMountain::default();
    let size = mountain.cells as f32 * mountain.cell_size;
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(mountain.build());
    app.world_mut().spawn(AvalancheTerrain::new(handle));
    app.world_mut().spawn(ReleaseZone::rect(Vec2::new(0.5 * size, 0.12 * size + 12.0), Vec2::new(30.0, 12.0), 3.0));
    app.insert_resource(SimReadback { enabled: true, interval: 1 });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(40);
    let (mut rest, mut fastest) = (None, 0.0f32);
    for _ in 0..320 {
        app.update();
        let stats = app.world().resource::<SimStats>();
        fastest = fastest.max(stats.max_speed);
        if stats.live > 0 && stats.mean_speed < 1e-3 && stats.max_speed < 1e-2 {
            rest = Some(stats.sim_time);
            break;
        }
    }
    let stats = app.world().resource::<SimStats>().clone();
    assert!(stats.live > 1000, "most of the snow stays on the mountain: {stats:?}");
    let rest = rest.unwrap_or_else(|| panic!("the snow comes to rest: {stats:?}"));
    assert!(rest > 10.0 && fastest > 10.0, "it flowed first (up to {fastest} m/s; at rest after {rest} s)");
    println!("the avalanche scene: up to {fastest:.1} m/s, at rest after {rest:.1} s");
}

/// With every plugin (the ice one included), no system of this crate in `PostUpdate` has an
/// unresolved order against another that conflicts with it, and `AvalancheSystems::Bodies` reads
/// the transforms propagated this frame (as bevy_rapier's CI checks its own schedule).
#[test]
fn this_crates_post_update_systems_have_no_ambiguous_order() {
    for ice in [true, false] {
        let mut app = App::new();
        app.add_plugins((MinimalPlugins, AssetPlugin::default(), TransformPlugin, AvalanchePlugins));
        if ice {
            app.add_plugins(IcePlugin);
        }
        let ours = ambiguous_pairs_of_this_crate(&mut app);
        assert!(ours.is_empty(), "ice plugin {ice}: ambiguous pairs:\n{}", ours.join("\n"));
    }
}

/// With the renderer and every plugin, no system of this crate in the render app's schedules
/// (`RenderStartup`, `Render`, `RenderGraph`, each camera's `Core3d`) has an unresolved order against another that conflicts
/// with it. (Extraction systems cannot be built without the main world; each writes only
/// render-world state its own plugin owns.)
#[test]
fn this_crates_render_systems_have_no_ambiguous_order() {
    use bevy::core_pipeline::schedule::Core3d;
    use bevy::render::renderer::RenderGraph;
    use bevy::render::{Render, RenderApp};
    let mut app = App::new();
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins, IcePlugin, AvalancheUiPlugin));
    finish_for_manual_updates(&mut app);
    let world = app.sub_app_mut(RenderApp).world_mut();
    let mut ours = ambiguous_pairs_in(world, bevy::render::RenderStartup);
    ours.extend(ambiguous_pairs_in(world, Render));
    ours.extend(ambiguous_pairs_in(world, RenderGraph));
    ours.extend(ambiguous_pairs_in(world, Core3d));
    assert!(ours.is_empty(), "ambiguous pairs in the render app:\n{}", ours.join("\n"));
}

/// The pairs of conflicting `PostUpdate` systems with no order between them that involve a
/// system of this crate.
fn ambiguous_pairs_of_this_crate(app: &mut App) -> Vec<String> {
    app.finish();
    app.cleanup();
    ambiguous_pairs_in(app.world_mut(), PostUpdate)
}

/// The pairs of conflicting systems of `label` in `world` with no order between them that
/// involve a system of this crate.
fn ambiguous_pairs_in(world: &mut World, label: impl bevy::ecs::schedule::ScheduleLabel + Clone) -> Vec<String> {
    use bevy::ecs::schedule::{LogLevel, ScheduleBuildSettings};
    let mut schedule = world.resource_mut::<Schedules>().remove(label.clone()).unwrap_or_else(|| panic!("{label:?} exists"));
    schedule.set_build_settings(ScheduleBuildSettings { ambiguity_detection: LogLevel::Warn, ..default() });
    schedule.initialize(world).unwrap_or_else(|e| panic!("{label:?} builds: {e}"));
    let names: std::collections::HashMap<_, _> = schedule.systems().expect("built").map(|(key, system)| (key, system.name().to_string())).collect();
    let components = world.components();
    let pairs = schedule
        .graph()
        .conflicting_systems()
        .0
        .iter()
        .map(|(a, b, on)| (&names[a], &names[b], on.iter().map(|&c| components.get_name(c).map(|n| n.to_string())).collect::<Vec<_>>()))
        .filter(|(a, b, _)| a.contains("bevy_avalanche") || b.contains("bevy_avalanche"))
        .map(|(a, b, on)| format!("{label:?}: {a} / {b} on {on:?}"))
        .collect();
    world.resource_mut::<Schedules>().insert(schedule);
    pairs
}

#[test]
fn a_pushed_body_comes_with_its_velocity() {
    let mut world = World::new();
    let body = world.spawn(SnowImpulse::default()).id();
    assert_eq!(world.get::<SnowBodyVelocity>(body), Some(&SnowBodyVelocity::default()));
}

/// The particle layout is a shader library an app's own shaders can import: the app holds a
/// shader with the import path `bevy_avalanche::particle` whose `Particle` is the Rust one.
#[test]
fn the_particle_layout_is_a_shader_library() {
    use bevy::shader::{Shader, ShaderImport};
    use bevy_avalanche::sim::layout::Particle;
    let mut app = App::new();
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins));
    finish_for_manual_updates(&mut app);
    for _ in 0..5 {
        app.update();
    }
    let shaders = app.world().resource::<Assets<Shader>>();
    let library = shaders
        .iter()
        .map(|(_, s)| s)
        .find(|s| s.import_path == ShaderImport::Custom("bevy_avalanche::particle".into()))
        .expect("a shader with the import path bevy_avalanche::particle");
    let source = match &library.source {
        bevy::shader::Source::Wgsl(text) => bevy_avalanche::compute::wgsl_source(&[text]),
        other => panic!("not WGSL: {other:?}"),
    };
    let module = naga::front::wgsl::parse_str(&source).expect("the library parses as WGSL");
    let ty = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("Particle")).expect("it declares Particle").1;
    assert_eq!(ty.inner.size(module.to_ctx()) as usize, std::mem::size_of::<Particle>());
}

/// The example scenes put Bevy's sky (an `Atmosphere`) over their camera only on a hardware
/// adapter (on the software one the tests run on, it crashes), keeping the flat clear colour;
/// the camera multisamples as `--msaa` says, and a sample count Bevy lacks is refused.
#[test]
fn scene_sky_only_on_hardware() {
    use avalanche_examples::scene::{SceneArgs, scene_app, spawn_scene_camera, spawn_sun, wants_sky};
    use clap::Parser;
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        scene: SceneArgs,
    }
    let err = Cli::try_parse_from(["scene", "--msaa", "2"]).err().expect("2 samples (not guaranteed by WebGPU) are refused");
    assert!(err.to_string().contains("--msaa"), "{err}");
    let args = Cli::parse_from(["scene", "--headless", "--width", "64", "--height", "36", "--msaa", "1"]).scene;
    let mut app = scene_app(&args, "sky");
    app.add_systems(Startup, |mut commands: Commands, mut images: ResMut<Assets<Image>>, args: Res<SceneArgs>| {
        spawn_sun(&mut commands, Vec3::new(10.0, 10.0, 0.0), Vec3::ZERO);
        spawn_scene_camera(&mut commands, &mut images, &args, Transform::from_xyz(0.0, 5.0, 20.0).looking_at(Vec3::ZERO, Vec3::Y));
    });
    finish_for_manual_updates(&mut app);
    for _ in 0..3 {
        app.update();
    }
    let hardware = wants_sky(app.world().resource::<bevy::render::renderer::RenderAdapterInfo>());
    let world = app.world_mut();
    let skies = world.query::<&bevy::light::Atmosphere>().iter(world).count();
    assert_eq!(skies, usize::from(hardware), "one sky on hardware, none on a software adapter");
    let suns: Vec<f32> = world.query::<&DirectionalLight>().iter(world).map(|l| l.illuminance).collect();
    let expected = if hardware { bevy::light::light_consts::lux::RAW_SUNLIGHT } else { 9_000.0 };
    assert_eq!(suns, vec![expected], "the sun is raw sunlight under the sky, else the scene's own");
    let msaa: Vec<Msaa> = world.query_filtered::<&Msaa, With<Camera3d>>().iter(world).copied().collect();
    assert_eq!(msaa, vec![Msaa::Off]);
}
