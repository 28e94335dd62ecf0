//! Terrain: heightmap assets, collision planes and the visible mesh.

pub mod asc;
pub mod heightmap;
pub mod loader;
pub mod mesh;
pub mod planes;
pub mod png;
pub mod procedural;

use bevy::asset::AssetLoadFailedEvent;
use bevy::prelude::*;

pub use heightmap::{Heightmap, HeightmapError};
pub use planes::TerrainPlanes;
pub use procedural::ProceduralMountain;

use crate::AvalancheSystems;

/// The avalanche's ground. Spawn one entity with it; when its heightmap is loaded the plugin
/// builds [`TerrainPlanes`] and, unless `mesh` is false, adds a mesh and material to the entity.
#[derive(Component, Clone, Debug)]
#[require(Transform, Visibility)]
pub struct AvalancheTerrain {
    pub heightmap: Handle<Heightmap>,
    pub mesh: bool,
}

impl AvalancheTerrain {
    pub fn new(heightmap: Handle<Heightmap>) -> Self {
        Self { heightmap, mesh: true }
    }
}

/// Sent when the terrain's heightmap fails to load; the previous terrain (if any) stays active.
#[derive(Message, Clone, Debug)]
pub struct TerrainLoadFailed {
    pub path: String,
    pub error: String,
}

/// Loads heightmaps and keeps [`TerrainPlanes`] in step with the [`AvalancheTerrain`].
pub struct TerrainPlugin;

impl Plugin for TerrainPlugin {
    fn build(&self, app: &mut App) {
        app.init_asset::<Heightmap>()
            .init_asset_loader::<loader::HeightmapLoader>()
            .add_message::<TerrainLoadFailed>()
            .add_systems(
                PostUpdate,
                (report_failed_loads, rebuild_terrain).chain().in_set(AvalancheSystems::Terrain),
            );
    }
}

fn report_failed_loads(
    mut failed: MessageReader<AssetLoadFailedEvent<Heightmap>>,
    mut out: MessageWriter<TerrainLoadFailed>,
) {
    for e in failed.read() {
        error!("terrain heightmap `{}` failed to load: {}; keeping the previous terrain", e.path, e.error);
        out.write(TerrainLoadFailed { path: e.path.to_string(), error: e.error.to_string() });
    }
}

/// Rebuilds planes (and the mesh) when the terrain entity or its heightmap changes.
fn rebuild_terrain(
    mut commands: Commands,
    mut events: MessageReader<AssetEvent<Heightmap>>,
    terrains: Query<(Entity, Ref<AvalancheTerrain>)>,
    maps: Res<Assets<Heightmap>>,
    planes: Option<Res<TerrainPlanes>>,
    mut meshes: Option<ResMut<Assets<Mesh>>>,
    mut materials: Option<ResMut<Assets<StandardMaterial>>>,
) {
    let changed: Vec<AssetId<Heightmap>> = events
        .read()
        .filter_map(|e| match e {
            AssetEvent::LoadedWithDependencies { id } | AssetEvent::Modified { id } => Some(*id),
            _ => None,
        })
        .collect();
    let built = planes.as_ref().map_or(0, |p| p.generation);
    for (entity, terrain) in &terrains {
        let id = terrain.heightmap.id();
        if !(terrain.is_changed() || changed.contains(&id)) {
            continue;
        }
        let Some(map) = maps.get(id) else { continue };
        commands.insert_resource(TerrainPlanes::from_heightmap(map, built + 1));
        if let (true, Some(meshes), Some(materials)) = (terrain.mesh, meshes.as_mut(), materials.as_mut()) {
            commands.entity(entity).insert((
                Mesh3d(meshes.add(mesh::terrain_mesh(map))),
                MeshMaterial3d(materials.add(StandardMaterial {
                    base_color: Color::srgb(0.74, 0.78, 0.86),
                    perceptual_roughness: 0.9,
                    ..default()
                })),
            ));
        }
        info!("terrain ready: {} × {} samples, cell {} m", map.width, map.depth, map.cell_size);
        break;
    }
}
