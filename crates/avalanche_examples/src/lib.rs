//! What bevy_avalanche's examples and tests share, and no game needs: the default scene (the
//! procedural mountain with a slab of snow near its top), the example app with its command line,
//! camera, keys and HUD, and Bevy's plugins set up to run without a window.

pub mod headless;
pub mod release;
pub mod scene;
pub mod soak;

use bevy::prelude::*;
use bevy_avalanche::sim::spawn::ReleaseZone;
use bevy_avalanche::terrain::{AvalancheTerrain, Heightmap, ProceduralMountain};

/// Spawns the mountain and a release zone of `half_size` (m, x and z) and `depth` (m) in the
/// valley below the summit; returns the terrain entity.
pub fn spawn_demo_slope(commands: &mut Commands, maps: &mut Assets<Heightmap>, mountain: ProceduralMountain, half_size: Vec2, depth: f32) -> Entity {
    let terrain = commands.spawn(AvalancheTerrain::new(maps.add(mountain.build()))).id();
    commands.spawn(demo_release(&mountain, half_size, depth));
    terrain
}

/// The demo slope's release zone: `half_size` (m, x and z) and `depth` (m), centred across the
/// map, its upper edge 0.12 of the map's size down from the summit's side (z = 0).
pub fn demo_release(mountain: &ProceduralMountain, half_size: Vec2, depth: f32) -> ReleaseZone {
    let size = mountain.cells as f32 * mountain.cell_size;
    ReleaseZone::rect(Vec2::new(0.5 * size, 0.12 * size + half_size.y), half_size, depth)
}
