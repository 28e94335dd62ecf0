//! Terrain: heightmap assets, collision planes and the visible mesh.

pub mod asc;
pub mod heightmap;
pub mod loader;
pub mod mesh;
pub mod planes;
pub mod png;
pub mod procedural;
pub mod texture;

use bevy::asset::AssetLoadFailedEvent;
use bevy::prelude::*;

pub use heightmap::{Heightmap, HeightmapError};
pub use mesh::TerrainLod;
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
            .init_resource::<TerrainLod>()
            .register_type::<TerrainLod>()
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

/// Marks the level-of-detail chunk meshes spawned for a terrain.
#[derive(Component)]
pub struct TerrainChunk;

/// Rebuilds planes (and the chunk meshes) when the terrain entity or its heightmap changes.
#[allow(clippy::too_many_arguments)]
fn rebuild_terrain(
    mut commands: Commands,
    mut events: MessageReader<AssetEvent<Heightmap>>,
    terrains: Query<(Entity, Ref<AvalancheTerrain>, Option<&Children>)>,
    chunks: Query<(), With<TerrainChunk>>,
    maps: Res<Assets<Heightmap>>,
    lod: Res<TerrainLod>,
    planes: Option<Res<TerrainPlanes>>,
    mut meshes: Option<ResMut<Assets<Mesh>>>,
    mut materials: Option<ResMut<Assets<StandardMaterial>>>,
    mut images: Option<ResMut<Assets<Image>>>,
    mut material: Local<Option<Handle<StandardMaterial>>>,
) {
    let changed: Vec<AssetId<Heightmap>> = events
        .read()
        .filter_map(|e| match e {
            AssetEvent::LoadedWithDependencies { id } | AssetEvent::Modified { id } => Some(*id),
            _ => None,
        })
        .collect();
    let built = planes.as_ref().map_or(0, |p| p.generation);
    for (entity, terrain, children) in &terrains {
        let id = terrain.heightmap.id();
        if !(terrain.is_changed() || changed.contains(&id)) {
            continue;
        }
        let Some(map) = maps.get(id) else { continue };
        commands.insert_resource(TerrainPlanes::from_heightmap(map, built + 1));
        for child in children.into_iter().flatten() {
            if chunks.contains(*child) {
                commands.entity(*child).despawn();
            }
        }
        if let (true, Some(meshes), Some(materials), Some(images)) = (terrain.mesh, meshes.as_mut(), materials.as_mut(), images.as_mut()) {
            let material = material.get_or_insert_with(|| materials.add(texture::snow_ground_material(images))).clone();
            let skirt = 2.0 * map.cell_size * (1 << lod.distances.len()) as f32;
            for level in mesh::chunk_levels(map, &lod) {
                let (lo, hi) = level.cells;
                let chunk = mesh::chunk_mesh(map, lo.x, lo.y, hi.x, hi.y, level.step, if level.range.is_some() { skirt } else { 0.0 });
                let mut e = commands.spawn((TerrainChunk, Mesh3d(meshes.add(chunk)), MeshMaterial3d(material.clone()), ChildOf(entity)));
                if let Some((start, end)) = level.range {
                    let f = 0.5 * lod.fade;
                    e.insert(bevy::camera::visibility::VisibilityRange {
                        start_margin: (start - f).max(0.0)..(start + f).max(0.0),
                        end_margin: (end - f)..(end + f),
                        use_aabb: true,
                    });
                }
            }
        }
        info!("terrain ready: {} × {} samples, cell {} m", map.width, map.depth, map.cell_size);
        break;
    }
}
