//! What the example scenes share: command-line options, the app (window or off-screen), the
//! camera, keys, the HUD, screenshots and the `--bench` report.

use std::path::PathBuf;

use bevy::camera::Exposure;
use bevy::camera_controller::free_camera::{FreeCamera, FreeCameraPlugin};
use bevy::diagnostic::{DiagnosticPath, DiagnosticsStore, FrameTimeDiagnosticsPlugin};
use bevy::light::atmosphere::ScatteringMedium;
use bevy::light::{Atmosphere, light_consts::lux};
use bevy::pbr::{AtmosphereSettings, DistanceFog, FogFalloff};
use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, save_to_disk};
use bevy::window::ExitCondition;

use crate::headless::headless_plugins;
use bevy_avalanche::AvalanchePlugins;
use bevy_avalanche::clock::{AvalancheSim, ClockMode};
use bevy_avalanche::render::{SnowGlitter, SnowRendering};
use bevy_avalanche::sim::ResetAvalanche;
use bevy_avalanche::sim::spawn::ReleaseZone;
use bevy_avalanche::sim::stats::{SimReadback, SimStats};

/// Options every example scene takes.
#[derive(clap::Args, Resource, Clone, Debug)]
pub struct SceneArgs {
    /// Render off-screen, without a window.
    #[arg(long)]
    pub headless: bool,
    /// Frames to run before the screenshot and exit (headless).
    #[arg(long, default_value_t = 120)]
    pub frames: u32,
    /// Save a PNG of the last frame.
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
    /// Output size for headless rendering.
    #[arg(long, default_value_t = 960)]
    pub width: u32,
    #[arg(long, default_value_t = 540)]
    pub height: u32,
    /// Fixed substeps per frame (headless runs are deterministic).
    #[arg(long, default_value_t = 6)]
    pub substeps: u32,
    /// Headless benchmark: print the frame time and the GPU time of each pass (timestamp
    /// queries, where the adapter has them) averaged over the run.
    #[arg(long)]
    pub bench: bool,
    /// With --bench: also write its figures to this JSON file.
    #[arg(long)]
    pub bench_json: Option<PathBuf>,
    /// Show the parameter panel from the start (windowed runs show it; toggle with F1).
    #[arg(long)]
    pub panel: bool,
    /// Multisample anti-aliasing: samples per pixel, 4 (Bevy's default) or 1 (off, which on a
    /// software renderer roughly halves the cost of drawing the terrain and the sprites).
    #[arg(long, value_enum, default_value = "4")]
    pub msaa: MsaaSamples,
}

/// The scene camera's multisampling, as `--msaa` names it: the sample counts WebGPU guarantees.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MsaaSamples {
    #[value(name = "1")]
    Off,
    #[value(name = "4")]
    Four,
}

impl From<MsaaSamples> for Msaa {
    fn from(samples: MsaaSamples) -> Self {
        match samples {
            MsaaSamples::Off => Msaa::Off,
            MsaaSamples::Four => Msaa::Sample4,
        }
    }
}

impl SceneArgs {
    /// Falls back to off-screen rendering (and `default_shot`) when there is no display.
    pub fn resolve(&mut self, default_shot: &str) {
        self.bench |= self.bench_json.is_some();
        self.headless |= self.bench;
        if !self.headless && std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
            eprintln!("No display found: rendering off-screen to {default_shot} instead (see --help).");
            self.headless = true;
            self.screenshot.get_or_insert_with(|| PathBuf::from(default_shot));
        }
    }
}

/// An app with [`AvalanchePlugins`] and a window (fly camera, keys, HUD) or off-screen (fixed
/// substeps, readback, capture).
pub fn scene_app(args: &SceneArgs, title: &str) -> App {
    let mut app = App::new();
    if args.headless {
        app.add_plugins(headless_plugins());
    } else {
        app.add_plugins(DefaultPlugins.set(WindowPlugin {
            primary_window: Some(Window { title: title.into(), ..default() }),
            exit_condition: ExitCondition::OnPrimaryClosed,
            ..default()
        }))
        .add_plugins(FreeCameraPlugin)
        .add_systems(Update, (keys, hud));
    }
    app.add_plugins(AvalanchePlugins);
    if !app.is_plugin_added::<FrameTimeDiagnosticsPlugin>() {
        app.add_plugins(FrameTimeDiagnosticsPlugin::default());
    }
    if args.bench && !app.is_plugin_added::<bevy::render::diagnostic::RenderDiagnosticsPlugin>() {
        app.add_plugins(bevy::render::diagnostic::RenderDiagnosticsPlugin);
    }
    app.add_systems(Update, add_sky);
    app.insert_resource(ClearColor(Color::srgb(0.62, 0.74, 0.88)))
        .insert_resource(GlobalAmbientLight { brightness: 500.0, ..default() })
        .insert_resource(args.clone());
    if args.headless {
        app.insert_resource(SimReadback { enabled: true, interval: 10 });
        app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(args.substeps);
        app.add_systems(Update, headless_capture);
    }
    app
}

/// Runs the app; a failed exit ends the process with status 1.
pub fn run_scene(mut app: App, name: &str) {
    let exit = app.run();
    if exit.is_error() {
        eprintln!("{name}: {exit:?}");
        std::process::exit(1);
    }
}

/// The render target of an off-screen camera.
#[derive(Resource)]
pub struct HeadlessTarget(pub Handle<Image>);

/// Spawns the scene camera at `transform` with fog, snow rendering and glitter, rendering to an
/// image when headless; windowed, also the HUD text.
pub fn spawn_scene_camera(commands: &mut Commands, images: &mut Assets<Image>, args: &SceneArgs, transform: Transform) -> Entity {
    let mut camera = commands.spawn((
        Camera3d::default(),
        transform,
        DistanceFog {
            color: Color::srgba(0.68, 0.77, 0.88, 1.0),
            directional_light_color: Color::srgba(1.0, 0.95, 0.85, 0.4),
            directional_light_exponent: 20.0,
            falloff: FogFalloff::Linear { start: 120.0, end: 600.0 },
        },
        // HDR: the snow writes linear radiance and Bevy tonemaps it (the panel draws over it; a
        // test holds that).
        bevy::camera::Hdr,
        SnowRendering::default(),
        SnowGlitter::default(),
        Msaa::from(args.msaa),
        FreeCamera::default(),
        SceneCamera,
    ));
    let id = camera.id();
    if args.headless {
        let image = Image::new_target_texture(args.width, args.height, bevy::render::render_resource::TextureFormat::Rgba8UnormSrgb, None);
        let handle = images.add(image);
        camera.insert(bevy::camera::RenderTarget::Image(handle.clone().into()));
        commands.insert_resource(HeadlessTarget(handle));
    } else {
        // Dark backing, so the text reads over snow; the default font has no `·`, so `|` separates.
        commands.spawn((
            Text::new(""),
            TextColor(Color::WHITE),
            BackgroundColor(Color::srgba(0.0, 0.0, 0.0, 0.55)),
            Node { position_type: PositionType::Absolute, bottom: px(8), left: px(8), padding: UiRect::all(px(6)), ..default() },
            Hud,
        ));
    }
    id
}

/// The camera [`spawn_scene_camera`] made.
#[derive(Component)]
pub struct SceneCamera;

/// Puts Bevy's physically based sky ([`Atmosphere`] with the sun at raw sunlight and the
/// exposure it needs) over the scene once the adapter is known, when it is hardware: on Mesa's
/// software Vulkan (lavapipe 22.3) the atmosphere's passes crash the process, so there the flat
/// clear colour stays.
fn add_sky(
    mut commands: Commands,
    adapter: Option<Res<bevy::render::renderer::RenderAdapterInfo>>,
    cameras: Query<Entity, With<SceneCamera>>,
    mut suns: Query<&mut DirectionalLight>,
    mut media: ResMut<Assets<ScatteringMedium>>,
    mut done: Local<bool>,
) {
    let Some(adapter) = adapter else { return };
    if *done || cameras.is_empty() {
        return;
    }
    *done = true;
    if !wants_sky(&adapter) {
        return;
    }
    commands.spawn(Atmosphere::earth(media.add(ScatteringMedium::earth(256, 256))));
    for camera in &cameras {
        commands.entity(camera).insert((AtmosphereSettings::default(), Exposure { ev100: 13.0 }));
    }
    for mut sun in &mut suns {
        sun.illuminance = lux::RAW_SUNLIGHT;
    }
}

/// Whether the scenes draw Bevy's sky on this adapter: not on a software (CPU) one.
pub fn wants_sky(adapter: &bevy::render::renderer::RenderAdapterInfo) -> bool {
    adapter.device_type != wgpu::DeviceType::Cpu
}

/// The scene's sun.
pub fn spawn_sun(commands: &mut Commands, from: Vec3, towards: Vec3) {
    commands.spawn((
        DirectionalLight { illuminance: 9_000.0, shadow_maps_enabled: true, ..default() },
        Transform::from_translation(from).looking_at(towards, Vec3::Y),
    ));
}

fn headless_capture(
    mut commands: Commands,
    mut frame: Local<u32>,
    args: Res<SceneArgs>,
    target: Option<Res<HeadlessTarget>>,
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
        if let (Some(path), Some(target)) = (&args.screenshot, target) {
            commands.spawn(Screenshot::image(target.0.clone())).observe(save_to_disk(path.clone()));
        }
    }
    if *frame > args.frames + 3 {
        exit.write(AppExit::Success);
    }
}

/// Frame time and GPU time per pass, averaged over the later half of the run (the first frames
/// compile pipelines and release the snow).
fn print_bench(diagnostics: &DiagnosticsStore, stats: &SimStats, args: &SceneArgs) {
    let avg = |path: &str| {
        let values: Vec<f64> = diagnostics.get(&DiagnosticPath::new(path.to_string()))?.values().copied().collect();
        let later = &values[values.len() / 2..];
        (!later.is_empty()).then(|| later.iter().sum::<f64>() / later.len() as f64)
    };
    let msaa = Msaa::from(args.msaa).samples();
    let mut report = BenchReport { slots: stats.slots, substeps: args.substeps, width: args.width, height: args.height, msaa, ..default() };
    println!("{} particles, {} substeps per frame, {}×{} px, MSAA {msaa}", stats.slots, args.substeps, args.width, args.height);
    println!("{:<12} {:>12} {:>12}", "pass", "GPU ms", "CPU ms");
    let show = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{v:.3}"));
    for pass in ["simulation", "mesher", "surface", "sprites", "glitter"] {
        let gpu = avg(&format!("render/avalanche_{pass}/elapsed_gpu"));
        let cpu = avg(&format!("render/avalanche_{pass}/elapsed_cpu"));
        println!("{pass:<12} {:>12} {:>12}", show(gpu), show(cpu));
        report.passes.insert(pass.into(), PassTimes { gpu_ms: gpu, cpu_ms: cpu });
    }
    // Bevy's own passes (shadows, the main pass's phases, post-processing), as its render
    // diagnostics name them.
    let mut others: Vec<(String, f64)> = diagnostics
        .iter()
        .filter_map(|d| {
            let path = d.path().as_str();
            let pass = path.strip_prefix("render/")?.strip_suffix("/elapsed_gpu")?;
            (!pass.starts_with("avalanche_")).then(|| avg(path).map(|v| (pass.to_string(), v)))?
        })
        .collect();
    others.sort_by(|a, b| b.1.total_cmp(&a.1));
    for (pass, gpu) in others {
        println!("  {pass:<26} {gpu:>8.3}");
        report.bevy_passes_gpu_ms.insert(pass, gpu);
    }
    report.frame_ms = avg(FrameTimeDiagnosticsPlugin::FRAME_TIME.as_str());
    println!("{:<12} {:>12}   (whole frame, wall clock)", "frame", report.frame_ms.map_or("n/a".into(), |v| format!("{v:.2}")));
    if let Some(path) = &args.bench_json {
        let json = serde_json::to_string_pretty(&report).expect("the report serialises");
        if let Err(e) = std::fs::write(path, json) {
            eprintln!("error: writing {}: {e}", path.display());
        }
    }
}

/// What `--bench` measured (ms, averaged over the later half of the run; `None`: not timed).
#[derive(serde::Serialize, Default)]
struct BenchReport {
    slots: u32,
    substeps: u32,
    width: u32,
    height: u32,
    /// Multisampling: samples per pixel.
    msaa: u32,
    /// Ours, by pass.
    passes: std::collections::BTreeMap<String, PassTimes>,
    /// Bevy's own passes, GPU time.
    bevy_passes_gpu_ms: std::collections::BTreeMap<String, f64>,
    /// The whole frame, wall clock.
    frame_ms: Option<f64>,
}

#[derive(serde::Serialize)]
struct PassTimes {
    gpu_ms: Option<f64>,
    cpu_ms: Option<f64>,
}

#[derive(Component)]
struct Hud;

/// What the toggles change on a camera.
type CameraToggles<'a> = (&'a mut SnowRendering, Has<DistanceFog>, Has<SnowGlitter>, Entity);

/// Space pause · N step · R reset · E release · 1 sprites · 2 surface · 3 glitter · 4 fog.
#[allow(clippy::too_many_arguments)]
fn keys(
    input: Res<ButtonInput<KeyCode>>,
    mut clock: ResMut<Time<AvalancheSim>>,
    mut reset: MessageWriter<ResetAvalanche>,
    mut cameras: Query<CameraToggles, With<Camera3d>>,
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
    let ms = diagnostics.get(&FrameTimeDiagnosticsPlugin::FRAME_TIME).and_then(|d| d.smoothed()).unwrap_or(0.0);
    text.0 = format!(
        "{:.1} ms/frame | {} particles | t = {:.1} s{}\nSpace pause | N step | R reset | E release | 1 sprites | 2 surface | 3 glitter | 4 fog | F1 panel | WASD/mouse fly",
        ms,
        stats.slots,
        clock.elapsed_secs(),
        if clock.context().paused { " (paused)" } else { "" }
    );
}
