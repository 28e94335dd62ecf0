//! The avalanche scene: a snowy mountain, snow released near the top, sprites and the
//! marching-cubes surface, fog, a fly camera and keys for every layer.
//!
//! `cargo run --example avalanche [-- path/to/dem.asc]`
//! `cargo run --example avalanche -- --headless --frames 120 --screenshot shot.png`

use std::path::PathBuf;

use bevy::camera_controller::free_camera::{FreeCamera, FreeCameraPlugin};
use bevy::diagnostic::{DiagnosticsStore, FrameTimeDiagnosticsPlugin};
use bevy::pbr::{DistanceFog, FogFalloff};
use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, save_to_disk};
use bevy::window::ExitCondition;
use bevy_avalanche::headless::headless_plugins;
use bevy_avalanche::prelude::*;
use bevy_avalanche::sim::spawn::ReleaseZone;
use clap::Parser;

#[derive(Parser, Resource, Clone)]
struct Args {
    /// A heightmap (.asc, or a 16-bit .png under assets/) instead of the procedural mountain.
    heightmap: Option<PathBuf>,
    /// Render off-screen, without a window.
    #[arg(long)]
    headless: bool,
    /// Frames to run before the screenshot and exit (headless).
    #[arg(long, default_value_t = 120)]
    frames: u32,
    /// Save a PNG of the last frame.
    #[arg(long)]
    screenshot: Option<PathBuf>,
    /// Output size for headless rendering.
    #[arg(long, default_value_t = 960)]
    width: u32,
    #[arg(long, default_value_t = 540)]
    height: u32,
    /// Fixed substeps per frame (headless runs are deterministic).
    #[arg(long, default_value_t = 6)]
    substeps: u32,
    /// Headless benchmark: print the frame time and the GPU time of each pass (timestamp
    /// queries, where the adapter has them) averaged over the run.
    #[arg(long)]
    bench: bool,
}

fn main() {
    let mut args = Args::parse();
    args.headless |= args.bench;
    if !args.headless && std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
        eprintln!("No display found: rendering off-screen to avalanche.png instead (see --help).");
        args.headless = true;
        args.screenshot.get_or_insert_with(|| PathBuf::from("avalanche.png"));
    }
    let mut app = App::new();
    if args.headless {
        app.add_plugins(headless_plugins());
    } else {
        app.add_plugins(DefaultPlugins.set(WindowPlugin {
            primary_window: Some(Window { title: "bevy_avalanche".into(), ..default() }),
            exit_condition: ExitCondition::OnPrimaryClosed,
            ..default()
        }))
        .add_plugins((FreeCameraPlugin, FrameTimeDiagnosticsPlugin::default()))
        .add_systems(Update, (keys, hud));
    }
    app.add_plugins(AvalanchePlugins)
        .insert_resource(ClearColor(Color::srgb(0.62, 0.74, 0.88)))
        .insert_resource(GlobalAmbientLight { brightness: 500.0, ..default() })
        .insert_resource(args.clone())
        .add_systems(Startup, setup);
    if args.bench {
        app.add_plugins((bevy::render::diagnostic::RenderDiagnosticsPlugin, FrameTimeDiagnosticsPlugin::default()));
    }
    if args.headless {
        app.insert_resource(SimReadback { enabled: true, interval: 10 });
        app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(args.substeps);
        app.add_systems(Update, headless_capture);
    }
    let exit = app.run();
    if exit.is_error() {
        eprintln!("avalanche: {exit:?}");
        std::process::exit(1);
    }
}

fn setup(mut commands: Commands, mut maps: ResMut<Assets<Heightmap>>, mut images: ResMut<Assets<Image>>, assets: Res<AssetServer>, args: Res<Args>) {
    let mountain = ProceduralMountain::default();
    let size = mountain.cells as f32 * mountain.cell_size;
    let map = match &args.heightmap {
        Some(path) => assets.load::<Heightmap>(path.to_string_lossy().into_owned()),
        None => maps.add(mountain.build()),
    };
    commands.spawn(AvalancheTerrain::new(map));
    commands.spawn(ReleaseZone::rect(Vec2::new(0.5 * size, 0.12 * size + 12.0), Vec2::new(30.0, 12.0), 3.0));
    commands.spawn((
        DirectionalLight { illuminance: 9_000.0, shadow_maps_enabled: true, ..default() },
        Transform::from_xyz(300.0, 140.0, 200.0).looking_at(Vec3::new(128.0, 0.0, 110.0), Vec3::Y),
    ));
    let mut camera = commands.spawn((
        Camera3d::default(),
        Transform::from_xyz(178.0, 88.0, 118.0).looking_at(Vec3::new(128.0, 66.0, 52.0), Vec3::Y),
        DistanceFog {
            color: Color::srgba(0.68, 0.77, 0.88, 1.0),
            directional_light_color: Color::srgba(1.0, 0.95, 0.85, 0.4),
            directional_light_exponent: 20.0,
            falloff: FogFalloff::Linear { start: 120.0, end: 600.0 },
        },
        bevy::camera::Hdr,
        SnowRendering::default(),
        SnowGlitter::default(),
        FreeCamera::default(),
    ));
    if args.headless {
        let image = Image::new_target_texture(args.width, args.height, bevy::render::render_resource::TextureFormat::Rgba8UnormSrgb, None);
        let handle = images.add(image);
        camera.insert(bevy::camera::RenderTarget::Image(handle.clone().into()));
        commands.insert_resource(HeadlessTarget(handle));
    } else {
        commands.spawn((
            Text::new(""),
            Node { position_type: PositionType::Absolute, top: px(8), left: px(8), ..default() },
            Hud,
        ));
    }
}

#[derive(Resource)]
struct HeadlessTarget(Handle<Image>);

fn headless_capture(
    mut commands: Commands,
    mut frame: Local<u32>,
    args: Res<Args>,
    target: Res<HeadlessTarget>,
    stats: Res<SimStats>,
    diagnostics: Res<DiagnosticsStore>,
    mut exit: MessageWriter<AppExit>,
) {
    *frame += 1;
    if *frame == args.frames {
        info!("{} particles live after {:.2} s", stats.live, stats.sim_time);
        if args.bench {
            print_bench(&diagnostics, &stats, &args);
        }
        if let Some(path) = &args.screenshot {
            commands.spawn(Screenshot::image(target.0.clone())).observe(save_to_disk(path.clone()));
        }
    }
    if *frame > args.frames + 3 {
        exit.write(AppExit::Success);
    }
}

/// Frame time and GPU time per pass, averaged over the diagnostics' history.
fn print_bench(diagnostics: &DiagnosticsStore, stats: &SimStats, args: &Args) {
    use bevy::diagnostic::DiagnosticPath;
    let avg = |path: &str| diagnostics.get(&DiagnosticPath::new(path.to_string())).and_then(|d| d.average());
    println!("{} particles, {} substeps per frame, {}×{} px", stats.slots, args.substeps, args.width, args.height);
    println!("{:<12} {:>12} {:>12}", "pass", "GPU ms", "CPU ms");
    for pass in ["simulation", "mesher", "surface", "sprites", "glitter"] {
        let gpu = avg(&format!("render/avalanche_{pass}/elapsed_gpu")).map_or("n/a".into(), |v| format!("{v:.3}"));
        let cpu = avg(&format!("render/avalanche_{pass}/elapsed_cpu")).map_or("n/a".into(), |v| format!("{v:.3}"));
        println!("{pass:<12} {gpu:>12} {cpu:>12}");
    }
    let frame = avg(FrameTimeDiagnosticsPlugin::FRAME_TIME.as_str()).map_or("n/a".into(), |v| format!("{v:.2}"));
    println!("{:<12} {:>12}   (whole frame, wall clock)", "frame", frame);
}

#[derive(Component)]
struct Hud;

fn keys(
    input: Res<ButtonInput<KeyCode>>,
    mut clock: ResMut<Time<AvalancheSim>>,
    mut reset: MessageWriter<ResetAvalanche>,
    mut cameras: Query<(&mut SnowRendering, Has<DistanceFog>, Has<SnowGlitter>, Entity), With<Camera3d>>,
    mut commands: Commands,
    mut fog_store: Local<Option<DistanceFog>>,
    fogs: Query<&DistanceFog>,
    zones: Query<&ReleaseZone>,
) {
    let sim = clock.context_mut();
    if input.just_pressed(KeyCode::Space) {
        sim.paused = !sim.paused;
    }
    if input.just_pressed(KeyCode::KeyN) {
        sim.single_step();
    }
    if input.just_pressed(KeyCode::KeyR) {
        reset.write(ResetAvalanche);
    }
    if input.just_pressed(KeyCode::KeyE)
        && let Some(zone) = zones.iter().next()
    {
        commands.spawn(zone.clone());
    }
    for (mut snow, has_fog, has_glitter, entity) in &mut cameras {
        if input.just_pressed(KeyCode::Digit1) {
            snow.sprites = !snow.sprites;
        }
        if input.just_pressed(KeyCode::Digit2) {
            snow.surface = !snow.surface;
        }
        if input.just_pressed(KeyCode::Digit3) {
            if has_glitter {
                commands.entity(entity).remove::<SnowGlitter>();
            } else {
                commands.entity(entity).insert(SnowGlitter::default());
            }
        }
        if input.just_pressed(KeyCode::Digit4) {
            if has_fog {
                *fog_store = fogs.get(entity).ok().cloned();
                commands.entity(entity).remove::<DistanceFog>();
            } else if let Some(fog) = fog_store.clone() {
                commands.entity(entity).insert(fog);
            }
        }
    }
}

fn hud(mut text: Single<&mut Text, With<Hud>>, stats: Res<SimStats>, diagnostics: Res<DiagnosticsStore>, clock: Res<Time<AvalancheSim>>) {
    let ms = diagnostics
        .get(&FrameTimeDiagnosticsPlugin::FRAME_TIME)
        .and_then(|d| d.smoothed())
        .unwrap_or(0.0);
    text.0 = format!(
        "{:.1} ms/frame · {} particles · t = {:.1} s{}\nSpace pause · N step · R reset · E release · 1 sprites · 2 surface · 3 glitter · 4 fog · WASD/mouse fly",
        ms,
        stats.slots,
        clock.elapsed_secs(),
        if clock.context().paused { " (paused)" } else { "" }
    );
}
