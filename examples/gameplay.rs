//! A small avalanche game: walk a player (a rapier kinematic character controller) over the
//! procedural mountain and throw a charge at the armed slab above; the blast releases it, the
//! avalanche runs down, the HUD shows the snow hitting the player and how deep they are buried,
//! and the pile stays, baked into the terrain. The slope reloads with fresh snow once the last
//! avalanche has settled, so the player can trigger it again and again.
//!
//! `cargo run --example gameplay` (WASD or arrows walk, F throws a charge, R resets)
//! `cargo run --example gameplay -- --headless --frames 120 --charge-at 10 --screenshot gameplay.png`
//! (headless, 72 substeps a frame; a charge is thrown at frame 10 and again each time the slope
//! has reloaded; `--frames 480` shows four avalanches, the slots in use logged every 10 s)

use avalanche_examples::scene::{SceneArgs, run_scene, scene_app, spawn_scene_camera, spawn_sun};
use bevy::camera_controller::free_camera::FreeCamera;
use bevy::prelude::*;
use bevy_avalanche::prelude::*;
use bevy_rapier3d::prelude::*;
use clap::Parser;

#[derive(Parser, Resource, Clone)]
struct Args {
    /// Headless: the frame the first charge is thrown at.
    #[arg(long, default_value_t = 10)]
    charge_at: u32,
    #[command(flatten)]
    scene: SceneArgs,
}

/// The armed slab's centre (x, z) and half extents (m) on the procedural mountain.
const SLAB: Vec2 = Vec2::new(128.0, 40.0);
const SLAB_HALF: Vec2 = Vec2::new(20.0, 8.0);
/// Where the player starts (x, z): in the slab's path.
const START: Vec2 = Vec2::new(132.0, 96.0);
/// Walking speed (m/s), the player's mass (kg) for the snow's push, and the fastest the snow
/// sweeps the player along (m/s: the body stands for the snow as an unmoving obstacle, so its
/// impulse is far more than a skier would take).
const SPEED: f32 = 6.0;
const PLAYER_MASS: f32 = 80.0;
const SWEPT: f32 = 5.0;
/// Flight time of a charge (s), its blast radius (m) and impulse (N·s at the centre).
const FLIGHT: f32 = 1.4;
const BLAST_RADIUS: f32 = 24.0;
const BLAST_IMPULSE: f32 = 150.0;

#[derive(Component)]
struct Player {
    /// Velocity from the snow's pushes (m/s), decaying.
    knock: Vec3,
    /// The snow impulse total already turned into `knock` (N·s).
    taken: Vec3,
}

#[derive(Component)]
struct Slope;

#[derive(Component)]
struct Charge {
    velocity: Vec3,
}

#[derive(Component)]
struct Hud;

/// What the HUD tells (the latest events, the charges thrown) and where the game stands.
#[derive(Resource, Default)]
struct GameLog {
    lines: Vec<String>,
    charges: u32,
    /// Headless: a scripted charge is on its way or has released the slope.
    scripted: bool,
    /// When the slope last broke loose (simulated s).
    released_at: Option<f32>,
    /// The most slots in use so far, and when (simulated s) `report` last wrote.
    peak_slots: u32,
    reported: f32,
}

impl GameLog {
    fn push(&mut self, line: String) {
        info!("{line}");
        self.lines.push(line);
        if self.lines.len() > 5 {
            self.lines.remove(0);
        }
    }
}

fn main() {
    let mut args = Args::parse();
    args.scene.resolve("gameplay.png");
    let mut app = scene_app(&args.scene, "bevy_avalanche: gameplay");
    app.add_plugins(IcePlugin)
        .insert_resource(SimConfig { capacity: 1 << 15, ..default() })
        .insert_resource(SimReadback { enabled: true, interval: 4 })
        .insert_resource(SnowBaking::default())
        .init_resource::<GameLog>()
        .insert_resource(args.clone())
        .add_systems(Startup, setup)
        .add_systems(Update, (walk, throw, fly_charges, follow_camera, reload_slope, log_events, hud, report).chain())
        .add_systems(PostUpdate, stand_on_snow.after(PhysicsSet::Writeback).before(bevy::transform::TransformSystems::Propagate));
    if args.scene.headless {
        // 0.25 s of snow a frame: the default 120 frames show the release, the run and the pile.
        app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(72);
    }
    run_scene(app, "gameplay");
}

fn setup(
    mut commands: Commands,
    mut maps: ResMut<Assets<Heightmap>>,
    mut images: ResMut<Assets<Image>>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    args: Res<Args>,
) {
    let mountain = ProceduralMountain::default();
    let map = mountain.build();
    let ground = |xz: Vec2| TerrainPlanes::from_heightmap(&map, 0).height_at(xz.x, xz.y).unwrap_or(0.0);
    let start = START.extend(ground(START) + 1.2).xzy();
    commands.spawn(AvalancheTerrain::new(maps.add(map)));
    commands.spawn((ReleaseZone::rect(SLAB, SLAB_HALF, 2.0), Armed, Slope));
    commands.spawn((
        Player { knock: Vec3::ZERO, taken: Vec3::ZERO },
        Mesh3d(meshes.add(Capsule3d::new(0.4, 1.0))),
        MeshMaterial3d(materials.add(Color::srgb(0.85, 0.2, 0.15))),
        Transform::from_translation(start),
        RigidBody::KinematicPositionBased,
        Collider::capsule_y(0.5, 0.4),
        KinematicCharacterController { snap_to_ground: Some(CharacterLength::Absolute(0.6)), ..default() },
        SnowCollider::new(SnowShape::Capsule { half_height: 0.5, radius: 0.4 }),
        SnowImpulse::default(),
        SnowContactEvents::new(20.0),
        SnowBurial::default(),
    ));
    spawn_sun(&mut commands, Vec3::new(300.0, 140.0, 200.0), Vec3::new(128.0, 0.0, 80.0));
    let camera = spawn_scene_camera(&mut commands, &mut images, &args.scene, Transform::default());
    // The camera follows the player: no fly camera (its keys walk the player).
    commands.entity(camera).remove::<FreeCamera>();
    commands.spawn((
        Text::new(""),
        TextFont { font_size: FontSize::Px(15.0), ..default() },
        TextColor(Color::WHITE),
        BackgroundColor(Color::srgba(0.0, 0.0, 0.0, 0.55)),
        Node { position_type: PositionType::Absolute, top: px(8), left: px(8), padding: UiRect::all(px(6)), ..default() },
        UiTargetCamera(camera),
        Hud,
    ));
}

/// WASD or arrows walk the player (world −z is uphill); gravity and the snow's pushes move it too.
fn walk(
    input: Res<ButtonInput<KeyCode>>,
    time: Res<Time>,
    mut players: Query<(&mut Player, &mut KinematicCharacterController, &SnowImpulse, Option<&KinematicCharacterControllerOutput>)>,
) {
    let dt = time.delta_secs();
    for (mut player, mut controller, snow, output) in &mut players {
        let key = |a: KeyCode, b: KeyCode| (input.pressed(a) || input.pressed(b)) as i32 as f32;
        let dir = Vec3::new(
            key(KeyCode::KeyD, KeyCode::ArrowRight) - key(KeyCode::KeyA, KeyCode::ArrowLeft),
            0.0,
            key(KeyCode::KeyS, KeyCode::ArrowDown) - key(KeyCode::KeyW, KeyCode::ArrowUp),
        );
        // The snow's impulse since the last frame pushes the player.
        let pushed = snow.total_linear - player.taken;
        player.taken = snow.total_linear;
        let grounded = output.is_some_and(|o| o.grounded);
        player.knock = (player.knock + pushed / PLAYER_MASS).clamp_length_max(SWEPT) * (1.0 - 2.0 * dt).max(0.0);
        let fall = if grounded { -1.0 } else { -9.81 };
        controller.translation = Some((dir.normalize_or_zero() * SPEED + player.knock + Vec3::Y * fall) * dt);
    }
}

/// Keeps the player on the terrain, on the ground and on the baked snow (rapier's heightfield is
/// the bare terrain; before it is built the player waits where it stands).
fn stand_on_snow(mut players: Query<&mut Transform, With<Player>>, deposit: Res<SnowDeposit>, planes: Option<Res<TerrainPlanes>>) {
    let surface = deposit.surface().or(planes.as_deref());
    let Some(surface) = surface else { return };
    let (lo, hi) = (surface.origin + 1.0, surface.origin + surface.size() - 1.0);
    for mut t in &mut players {
        let xz = t.translation.xz().clamp(lo, hi);
        (t.translation.x, t.translation.z) = (xz.x, xz.y);
        if let Some(ground) = surface.height_at(t.translation.x, t.translation.z)
            && t.translation.y < ground + 0.9
        {
            t.translation.y = ground + 0.9;
        }
    }
}

/// F (or, headless, the scripted frames) throws a charge from the player at the slab.
fn throw(
    mut commands: Commands,
    input: Res<ButtonInput<KeyCode>>,
    args: Res<Args>,
    players: Query<&Transform, With<Player>>,
    slope: Query<Has<Released>, With<Slope>>,
    (planes, mut log): (Option<Res<TerrainPlanes>>, ResMut<GameLog>),
    (mut meshes, mut materials, mut frame): (ResMut<Assets<Mesh>>, ResMut<Assets<StandardMaterial>>, Local<u32>),
) {
    *frame += 1;
    let (Ok(player), Some(planes)) = (players.single(), planes) else { return };
    let armed = slope.iter().any(|released| !released);
    let scripted = args.scene.headless && armed && *frame >= args.charge_at && !log.scripted;
    if !(input.just_pressed(KeyCode::KeyF) || scripted) {
        return;
    }
    let from = player.translation + Vec3::Y * 1.5;
    let target = SLAB.extend(planes.height_at(SLAB.x, SLAB.y).unwrap_or(0.0)).xzy();
    // The ballistic arc that lands on the slab's centre after FLIGHT seconds.
    let velocity = (target - from) / FLIGHT - 0.5 * Vec3::new(0.0, -9.81, 0.0) * FLIGHT;
    commands.spawn((
        Charge { velocity },
        Mesh3d(meshes.add(Sphere::new(0.35))),
        MeshMaterial3d(materials.add(StandardMaterial { base_color: Color::BLACK, emissive: LinearRgba::rgb(4.0, 1.2, 0.2), ..default() })),
        Transform::from_translation(from),
    ));
    log.charges += 1;
    let n = log.charges;
    log.push(format!("charge {n} thrown"));
    // One scripted charge per armed slope.
    log.scripted |= scripted;
}

/// Charges fly ballistically, on the snow's clock, and blast where they hit the ground.
fn fly_charges(
    mut commands: Commands,
    time: Res<Time<AvalancheSim>>,
    mut charges: Query<(Entity, &mut Charge, &mut Transform)>,
    planes: Option<Res<TerrainPlanes>>,
    mut blasts: MessageWriter<SnowBlast>,
) {
    let Some(planes) = planes else { return };
    let dt = time.delta_secs();
    for (entity, mut charge, mut transform) in &mut charges {
        charge.velocity.y -= 9.81 * dt;
        transform.translation += charge.velocity * dt;
        let p = transform.translation;
        match planes.height_at(p.x, p.z) {
            Some(ground) if p.y > ground => {}
            Some(_) => {
                blasts.write(SnowBlast { center: p, radius: BLAST_RADIUS, impulse: BLAST_IMPULSE });
                commands.entity(entity).despawn();
            }
            None => commands.entity(entity).despawn(),
        }
    }
}

/// A camera to the side of the player and above, looking between it and the snow (the moving
/// snow's centre, or the slab before it moves): the slope's profile, uphill to the left. It
/// backs off as the two draw apart, so both stay in the picture.
fn follow_camera(
    players: Query<&Transform, (With<Player>, Without<Camera3d>)>,
    mut cameras: Query<&mut Transform, With<Camera3d>>,
    stats: Res<SimStats>,
    mut focus: Local<Option<Vec3>>,
) {
    let Ok(player) = players.single() else { return };
    if stats.live > 0 && stats.centroid != Vec3::ZERO {
        *focus = Some(stats.centroid);
    }
    let snow = focus.unwrap_or(SLAB.extend(player.translation.y + 20.0).xzy());
    let middle = player.translation.lerp(snow, 0.5);
    // The default 45° field of view, 16:9: 1.1 × the separation keeps both ends in frame.
    let distance = (1.1 * player.translation.distance(snow)).max(55.0);
    for mut camera in &mut cameras {
        let eye = middle + Vec3::new(48.0, 26.0, 6.0).normalize() * distance;
        *camera = Transform::from_translation(eye).looking_at(middle, Vec3::Y);
    }
}

/// Headless, every 10 s of snow: where the game stands, so a long scripted run shows the slots
/// staying bounded while the slope is triggered again and again.
fn report(
    args: Res<Args>,
    stats: Res<SimStats>,
    time: Res<Time<AvalancheSim>>,
    config: Res<SimConfig>,
    players: Query<&Transform, With<Player>>,
    mut log: ResMut<GameLog>,
) {
    log.peak_slots = log.peak_slots.max(stats.slots);
    let t = time.elapsed_secs();
    if !args.scene.headless || t < log.reported + 10.0 {
        return;
    }
    log.reported = t;
    let at = players.single().map_or(Vec3::NAN, |p| p.translation);
    info!(
        "{t:.1} s: {} charges, {} released, {} live, {} baked, {} slots in use (peak {} of {}), player at ({:.0}, {:.0}, {:.0})",
        log.charges, stats.released, stats.live, stats.baked, stats.slots, log.peak_slots, config.capacity, at.x, at.y, at.z
    );
}

/// Once a released slope's snow has settled (all baked, or 30 s on), fresh snow arms it again.
fn reload_slope(
    mut commands: Commands,
    stats: Res<SimStats>,
    slope: Query<Entity, (With<Slope>, With<Released>)>,
    mut log: ResMut<GameLog>,
    time: Res<Time<AvalancheSim>>,
) {
    let Some(since) = log.released_at else { return };
    let after = time.elapsed_secs() - since;
    if !(stats.live == 0 && after > 3.0 || after > 30.0) {
        return;
    }
    for entity in &slope {
        commands.entity(entity).remove::<Released>();
    }
    (log.released_at, log.scripted) = (None, false);
    log.push(format!("the slope reloads: {} particles baked so far, {} slots in use", stats.baked, stats.slots));
}

fn log_events(
    mut started: MessageReader<SnowContactStarted>,
    mut ended: MessageReader<SnowContactEnded>,
    mut rejected: MessageReader<TriggerRejected>,
    released: Query<(), (With<Slope>, Added<Released>)>,
    time: Res<Time<AvalancheSim>>,
    mut log: ResMut<GameLog>,
) {
    let t = time.elapsed_secs();
    if !released.is_empty() {
        log.released_at = Some(t);
        log.push(format!("{t:.1} s: the slab breaks loose"));
    }
    for e in started.read() {
        log.push(format!("{t:.1} s: snow hits the player ({:.0} N s)", e.impulse));
    }
    for e in ended.read() {
        log.push(format!("{t:.1} s: the snow has passed (peak {:.0} N s)", e.peak_impulse));
    }
    for e in rejected.read() {
        log.push(format!("{t:.1} s: trigger refused: {:?}", e.error));
    }
}

fn hud(mut text: Single<&mut Text, With<Hud>>, stats: Res<SimStats>, deposit: Res<SnowDeposit>, log: Res<GameLog>, players: Query<&SnowBurial, With<Player>>) {
    let buried = players.iter().next().map_or(0.0, |b| b.depth);
    text.0 = format!(
        "WASD walk | F throw a charge | R reset\nburied {buried:.2} m | {} moving | {} baked, deposit {:.0} m3 | charges {}\n{}",
        stats.live,
        stats.baked,
        deposit.volume(),
        log.charges,
        log.lines.join("\n")
    );
}
