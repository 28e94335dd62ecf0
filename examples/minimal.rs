//! The smallest avalanche: the plugin, the procedural mountain, one release zone, a camera, and
//! particles drawn as gizmo spheres from the readback.
//!
//! `cargo run --example minimal` (with no display it says so and points to `headless`).

use avalanche_examples::spawn_demo_slope;
use bevy::prelude::*;
use bevy_avalanche::prelude::*;

fn main() {
    if std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
        eprintln!("No display found. Without a window, run: cargo run --example headless");
        return;
    }
    App::new()
        .add_plugins((DefaultPlugins, AvalanchePlugins))
        .insert_resource(SimReadback { enabled: true, interval: 1 })
        .insert_resource(ClearColor(Color::srgb(0.55, 0.7, 0.9)))
        .add_systems(Startup, setup)
        .add_systems(Update, (draw_particles, keys))
        .run();
}

fn setup(mut commands: Commands, mut maps: ResMut<Assets<Heightmap>>) {
    spawn_demo_slope(&mut commands, &mut maps, ProceduralMountain::default(), Vec2::new(30.0, 10.0), 3.0);
    commands.spawn((Camera3d::default(), Transform::from_xyz(128.0, 70.0, 290.0).looking_at(Vec3::new(128.0, 25.0, 90.0), Vec3::Y)));
    commands.spawn((
        DirectionalLight { illuminance: 12_000.0, shadow_maps_enabled: true, ..default() },
        Transform::from_xyz(0.0, 200.0, 100.0).looking_at(Vec3::new(128.0, 0.0, 128.0), Vec3::Y),
    ));
    commands.spawn((
        Text::new("Space: pause | S: single step | R: reset"),
        BackgroundColor(Color::srgba(0.0, 0.0, 0.0, 0.55)),
        Node { position_type: PositionType::Absolute, top: px(8), left: px(8), padding: UiRect::all(px(6)), ..default() },
    ));
}

fn draw_particles(mut gizmos: Gizmos, snapshot: Res<ParticleSnapshot>) {
    for p in snapshot.particles.iter().filter(|p| p.is_alive()) {
        let speed = p.velocity().length();
        let color = Color::srgb(0.85 + 0.01 * speed, 0.9, 1.0 - 0.02 * speed.min(20.0));
        gizmos.sphere(Isometry3d::from_translation(p.position()), p.radius(), color).resolution(6);
    }
}

fn keys(input: Res<ButtonInput<KeyCode>>, mut clock: ResMut<Time<AvalancheSim>>, mut reset: MessageWriter<ResetAvalanche>) {
    let sim = clock.context_mut();
    if input.just_pressed(KeyCode::Space) {
        sim.paused = !sim.paused;
    }
    if input.just_pressed(KeyCode::KeyS) {
        sim.single_step();
    }
    if input.just_pressed(KeyCode::KeyR) {
        reset.write(ResetAvalanche);
    }
}
