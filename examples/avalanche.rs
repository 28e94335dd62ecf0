//! The avalanche scene: a snowy mountain, snow released near the top, sprites and the
//! marching-cubes surface, fog, a fly camera, keys for every layer and the parameter panel (F1).
//!
//! `cargo run --example avalanche [-- path/to/dem.asc]`
//! `cargo run --example avalanche -- --headless --frames 120 --screenshot shot.png`

use std::path::PathBuf;

use avalanche_examples::scene::{SceneArgs, run_scene, scene_app, spawn_scene_camera, spawn_sun};
use bevy::prelude::*;
use bevy_avalanche::prelude::*;
use bevy_avalanche::sim::spawn::ReleaseZone;
use clap::Parser;

#[derive(Parser, Resource, Clone)]
struct Args {
    /// A heightmap (.asc, or a 16-bit .png under assets/) instead of the procedural mountain.
    heightmap: Option<PathBuf>,
    #[command(flatten)]
    scene: SceneArgs,
}

fn main() {
    let mut args = Args::parse();
    args.scene.resolve("avalanche.png");
    let mut app = scene_app(&args.scene, "bevy_avalanche");
    app.insert_resource(args.clone()).add_systems(Startup, setup);
    #[cfg(feature = "ui")]
    {
        app.add_plugins(AvalancheUiPlugin);
        app.world_mut().resource_mut::<bevy_avalanche::ui::AvalancheUi>().visible = !args.scene.headless || args.scene.panel;
    }
    run_scene(app, "avalanche");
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
    spawn_sun(&mut commands, Vec3::new(300.0, 140.0, 200.0), Vec3::new(128.0, 0.0, 110.0));
    let eye = Transform::from_xyz(178.0, 88.0, 118.0).looking_at(Vec3::new(128.0, 66.0, 52.0), Vec3::Y);
    spawn_scene_camera(&mut commands, &mut images, &args.scene, eye);
}
