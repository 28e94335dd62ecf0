//! The paper's third scene: an ice shelf on a cliff edge, pre-fractured into 232 slates held by
//! breakable joints, breaks loose and falls; then the snow is released behind it and flows over the
//! ledge, around trees and rocks, pushing the slates (two-way coupling, `--no-coupling` for the
//! paper's one-way behaviour). The parameter panel toggles with F1.
//!
//! `cargo run --example ice_slates`
//! `cargo run --example ice_slates -- --headless --frames 240 --screenshot ice.png`
//! `cargo run --example ice_slates -- --bench --particles 131072 --frames 60` (and `--slates 0`)

use avalanche_examples::release::{MAX_PARTICLES, config_for_release, zone_for_particles};
use avalanche_examples::scene::{SceneArgs, run_scene, scene_app, spawn_scene_camera, spawn_sun};
use bevy::prelude::*;
use bevy_avalanche::ice::cliff::IceCliff;
use bevy_avalanche::ice::obstacles::Obstacle;
use bevy_avalanche::ice::shelf::slate_mesh;
use bevy_avalanche::prelude::*;
use bevy_avalanche::sim::spawn::ReleaseZone;
use bevy_avalanche::terrain::TerrainPlanes;
use clap::Parser;

#[derive(Parser, Resource, Clone)]
struct Args {
    /// Ice slates in the shelf (0: the same scene without slates).
    #[arg(long, default_value_t = 232)]
    slates: usize,
    /// About how many snow particles to release (at most 8,388,608).
    #[arg(long, default_value_t = 24_000, value_parser = clap::value_parser!(u32).range(1..=MAX_PARTICLES as i64))]
    particles: u32,
    /// Snow and slates ignore each other (the paper's behaviour).
    #[arg(long)]
    no_coupling: bool,
    /// Seconds of simulated time before the shelf breaks loose, and before the snow is released.
    #[arg(long, default_value_t = 0.3)]
    break_at: f32,
    #[arg(long, default_value_t = 1.5)]
    release_at: f32,
    #[command(flatten)]
    scene: SceneArgs,
}

/// Particle radius (m).
const RADIUS: f32 = 0.3;

/// The release behind the ledge: a 56 m × 20 m slab as deep as lays about `particles` particles
/// on `cliff` (in whole layers: its ground there is one plane).
fn release(cliff: &IceCliff, particles: u32) -> ReleaseZone {
    let mid = 0.5 * cliff.cells.x as f32;
    let zone = ReleaseZone { radius: RADIUS, ..ReleaseZone::rect(Vec2::new(mid, cliff.ledge.x - 12.0), Vec2::new(28.0, 10.0), 2.0 * RADIUS) };
    zone_for_particles(&zone, particles.into(), 1.0, &TerrainPlanes::from_heightmap(&cliff.build(), 0))
}

/// The release the sequence lets go.
#[derive(Resource)]
struct Release(ReleaseZone);

fn main() {
    let mut args = Args::parse();
    args.scene.resolve("ice_slates.png");
    let mut app = scene_app(&args.scene, "bevy_avalanche: ice slates");
    // The wrapped grid as tall as the slab, so the slab does not fold onto itself: at 590,200
    // slots a 32-cell grid put five heights of the 101 m slab in each cell and the substep cost
    // 2.5× as much. The capacity is the slab's (no default's floor).
    let zone = release(&IceCliff::default(), args.particles);
    let config = config_for_release(SimConfig { capacity: 0, max_radius: RADIUS, ..default() }, &zone, args.particles);
    app.insert_resource(config)
        .insert_resource(SnowCoupling { two_way: !args.no_coupling, ..default() })
        .add_plugins(IcePlugin)
        .insert_resource(args.clone())
        .insert_resource(Release(zone))
        .add_systems(Startup, setup)
        .add_systems(Update, place_obstacles);
    #[cfg(feature = "ui")]
    {
        app.add_plugins(AvalancheUiPlugin);
        app.world_mut().resource_mut::<bevy_avalanche::ui::AvalancheUi>().visible = !args.scene.headless || args.scene.panel;
    }
    run_scene(app, "ice_slates");
}

fn setup(
    mut commands: Commands,
    mut maps: ResMut<Assets<Heightmap>>,
    mut images: ResMut<Assets<Image>>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    args: Res<Args>,
    release: Res<Release>,
) {
    let cliff = IceCliff::default();
    commands.spawn(AvalancheTerrain::new(maps.add(cliff.build())));
    let mid = 0.5 * cliff.cells.x as f32;
    let edge = cliff.ledge.y;
    if args.slates > 0 {
        let ice = materials.add(StandardMaterial {
            base_color: Color::srgba(0.72, 0.86, 0.97, 0.8),
            alpha_mode: AlphaMode::Blend,
            perceptual_roughness: 0.08,
            reflectance: 0.6,
            ..default()
        });
        // The slab overhangs the cliff by two thirds of its depth, held until the sequence lets go.
        let shelf =
            IceShelf { centre: Vec3::new(mid, cliff.ledge_y() + 0.02, edge + 3.0), slates: args.slates, hold_behind_z: Some(f32::INFINITY), ..default() };
        shelf.spawn(&mut commands, |slate| Some((meshes.add(slate_mesh(slate)), ice.clone())));
    }
    let zone = Some(release.0.clone());
    commands.insert_resource(IceSequence { break_at: args.break_at, release_at: args.release_at, release: zone, broken: false, released: false });
    spawn_sun(&mut commands, Vec3::new(mid + 120.0, 180.0, edge + 160.0), Vec3::new(mid, 50.0, edge));
    let eye = Transform::from_xyz(mid + 38.0, 76.0, edge + 62.0).looking_at(Vec3::new(mid - 4.0, 60.0, edge - 6.0), Vec3::Y);
    spawn_scene_camera(&mut commands, &mut images, &args.scene, eye);
}

/// Trees and rocks on the slope below the cliff, once the terrain's planes exist.
fn place_obstacles(
    mut commands: Commands,
    planes: Option<Res<TerrainPlanes>>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    mut done: Local<bool>,
) {
    let Some(planes) = planes else { return };
    if *done {
        return;
    }
    *done = true;
    let bark = materials.add(StandardMaterial { base_color: Color::srgb(0.28, 0.2, 0.14), perceptual_roughness: 0.9, ..default() });
    let needles = materials.add(StandardMaterial { base_color: Color::srgb(0.12, 0.24, 0.16), perceptual_roughness: 0.9, ..default() });
    let crown = meshes.add(Cone { radius: 1.8, height: 6.5 }.mesh().resolution(12).build());
    let stone = materials.add(StandardMaterial { base_color: Color::srgb(0.42, 0.42, 0.45), perceptual_roughness: 0.8, ..default() });
    let cliff = IceCliff::default();
    let mid = 0.5 * cliff.cells.x as f32;
    for i in 0..14 {
        let x = mid - 42.0 + (i % 7) as f32 * 14.0 + (i / 7) as f32 * 7.0;
        let z = cliff.ledge.y + 18.0 + (i / 7) as f32 * 16.0;
        let tree = Obstacle::Tree { height: 9.0, radius: 0.35 };
        if let Some(trunk) = tree.spawn(&mut commands, &planes, Vec2::new(x, z), Some((meshes.add(tree.mesh()), bark.clone()))) {
            // The crown is only looks: the snow meets the trunk.
            commands.spawn((Mesh3d(crown.clone()), MeshMaterial3d(needles.clone()), Transform::from_xyz(0.0, 2.2, 0.0), ChildOf(trunk)));
        }
    }
    for (k, at) in
        [(0, Vec2::new(mid - 12.0, cliff.ledge.y + 12.0)), (1, Vec2::new(mid + 16.0, cliff.ledge.y + 26.0)), (2, Vec2::new(mid + 4.0, cliff.ledge.y + 44.0))]
    {
        let rock = if k == 1 { Obstacle::Block { half_extents: Vec3::new(2.5, 1.5, 2.0), yaw: 0.6 } } else { Obstacle::Rock { radius: 2.2 } };
        rock.spawn(&mut commands, &planes, at, Some((meshes.add(rock.mesh()), stone.clone())));
    }
}
