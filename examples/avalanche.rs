//! The avalanche scene: a snowy mountain, snow released near the top, sprites and the
//! marching-cubes surface, fog, a fly camera, keys for every layer and the parameter panel (F1).
//!
//! `cargo run --example avalanche [-- path/to/dem.asc]`
//! `cargo run --example avalanche -- --headless --frames 120 --screenshot shot.png`
//! `cargo run --example avalanche -- --bench --particles 131072 --frames 30` (a wider, deeper slab)

use std::path::PathBuf;

use avalanche_examples::demo_release;
use avalanche_examples::release::{MAX_PARTICLES, config_for_release, zone_for_particles};
use avalanche_examples::scene::{SceneArgs, run_scene, scene_app, spawn_scene_camera, spawn_sun};
use bevy::prelude::*;
use bevy_avalanche::prelude::*;
use bevy_avalanche::sim::spawn::ReleaseZone;
use bevy_avalanche::terrain::TerrainPlanes;
use clap::Parser;

#[derive(Parser, Resource, Clone)]
struct Args {
    /// A heightmap (.asc, or a 16-bit .png under assets/) instead of the procedural mountain.
    heightmap: Option<PathBuf>,
    /// About how many snow particles to release (default: the slab of 60 m × 24 m × 3 m, about
    /// 4,900). The slab widens up to three times along each side, then deepens; it is sized on the
    /// procedural mountain, so no heightmap with it. At most 8,388,608.
    #[arg(long, conflicts_with = "heightmap", value_parser = clap::value_parser!(u32).range(1..=MAX_PARTICLES as i64))]
    particles: Option<u32>,
    #[command(flatten)]
    scene: SceneArgs,
}

fn main() {
    let mut args = Args::parse();
    args.scene.resolve("avalanche.png");
    let mut app = scene_app(&args.scene, "bevy_avalanche");
    let mountain = ProceduralMountain::default();
    let mut zone = slab(&mountain);
    if let Some(n) = args.particles {
        zone = zone_for_particles(&zone, n.into(), MAX_GROWTH, &TerrainPlanes::from_heightmap(&mountain.build(), 0));
        app.insert_resource(config_for_release(SimConfig::default(), &zone, n));
    }
    app.insert_resource(args.clone()).insert_resource(Release(zone)).add_systems(Startup, setup);
    #[cfg(feature = "ui")]
    {
        app.add_plugins(AvalancheUiPlugin);
        app.world_mut().resource_mut::<bevy_avalanche::ui::AvalancheUi>().visible = !args.scene.headless || args.scene.panel;
    }
    run_scene(app, "avalanche");
}

/// How far `--particles` may widen the slab along each side before it deepens it.
const MAX_GROWTH: f32 = 3.0;

/// The scene's release: a slab of 60 m × 24 m × 3 m near the top of the mountain.
fn slab(mountain: &ProceduralMountain) -> ReleaseZone {
    demo_release(mountain, Vec2::new(30.0, 12.0), 3.0)
}

/// The release the scene spawns.
#[derive(Resource)]
struct Release(ReleaseZone);

fn setup(
    mut commands: Commands,
    mut maps: ResMut<Assets<Heightmap>>,
    mut images: ResMut<Assets<Image>>,
    assets: Res<AssetServer>,
    args: Res<Args>,
    release: Res<Release>,
) {
    let map = match &args.heightmap {
        Some(path) => assets.load::<Heightmap>(path.to_string_lossy().into_owned()),
        None => maps.add(ProceduralMountain::default().build()),
    };
    commands.spawn(AvalancheTerrain::new(map));
    commands.spawn(release.0.clone());
    spawn_sun(&mut commands, Vec3::new(300.0, 140.0, 200.0), Vec3::new(128.0, 0.0, 110.0));
    let eye = Transform::from_xyz(178.0, 88.0, 118.0).looking_at(Vec3::new(128.0, 66.0, 52.0), Vec3::Y);
    spawn_scene_camera(&mut commands, &mut images, &args.scene, eye);
}
