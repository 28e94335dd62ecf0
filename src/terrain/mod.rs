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
pub use planes::{PlaneCache, TerrainPlanes};
pub use procedural::ProceduralMountain;

use crate::AvalancheSystems;

/// The avalanche's ground. Spawn one entity with it; when its heightmap is loaded the plugin
/// builds [`TerrainPlanes`] and, unless `mesh` is false, adds a mesh and material to the entity.
#[derive(Component, Clone, Debug)]
#[require(Transform, Visibility)]
pub struct AvalancheTerrain {
    /// The heightmap asset.
    pub heightmap: Handle<Heightmap>,
    /// Add a mesh and material for it.
    pub mesh: bool,
}

impl AvalancheTerrain {
    /// A terrain of `heightmap`, with a mesh.
    pub fn new(heightmap: Handle<Heightmap>) -> Self {
        Self { heightmap, mesh: true }
    }
}

/// Sent when the terrain's heightmap fails to load; the previous terrain (if any) stays active.
#[derive(Message, Clone, Debug)]
pub struct TerrainLoadFailed {
    /// The heightmap's asset path.
    pub path: String,
    /// Why it failed.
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
            .add_systems(PostUpdate, (report_failed_loads, rebuild_terrain).chain().in_set(AvalancheSystems::Terrain))
            .add_systems(
                PostUpdate,
                select_lod.after(bevy::transform::TransformSystems::Propagate).before(bevy::camera::visibility::VisibilitySystems::VisibilityPropagate),
            );
    }
}

fn report_failed_loads(mut failed: MessageReader<AssetLoadFailedEvent<Heightmap>>, mut out: MessageWriter<TerrainLoadFailed>) {
    for e in failed.read() {
        error!("terrain heightmap `{}` failed to load: {}; keeping the previous terrain", e.path, e.error);
        out.write(TerrainLoadFailed { path: e.path.to_string(), error: e.error.to_string() });
    }
}

/// A level-of-detail chunk mesh of the terrain: shown while the nearest camera's distance to
/// `centre` lies in `range` (m). Its mesh is [`mesh::chunk_mesh`] of `cells`, `step` and `skirt`
/// (remade over the snow deposit as it grows).
#[derive(Component, Clone, Copy, Debug)]
pub struct TerrainChunk {
    /// Centre of the chunk (m).
    pub centre: Vec3,
    /// Camera distances (m) between which it shows.
    pub range: (f32, f32),
    /// First and one-past-last cell (x, z).
    pub cells: (UVec2, UVec2),
    /// Cells per mesh quad.
    pub step: u32,
    /// How far the border drops (m; 0: no skirt).
    pub skirt: f32,
}

/// Shows each chunk's level for the nearest camera and hides the others (the skirts cover the
/// seams between neighbours at different levels).
fn select_lod(cameras: Query<&GlobalTransform, With<Camera3d>>, mut chunks: Query<(&TerrainChunk, &mut Visibility)>) {
    let eyes: Vec<Vec3> = cameras.iter().map(GlobalTransform::translation).collect();
    for (chunk, mut visibility) in &mut chunks {
        let d = eyes.iter().map(|e| e.distance(chunk.centre)).fold(f32::INFINITY, f32::min);
        let (lo, hi) = chunk.range;
        let shown = eyes.is_empty() && lo == 0.0 || d >= lo && d < hi;
        visibility.set_if_neq(if shown { Visibility::Inherited } else { Visibility::Hidden });
    }
}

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
                let skirt = if level.range.is_some() { skirt } else { 0.0 };
                let chunk = mesh::chunk_mesh(map, lo.x, lo.y, hi.x, hi.y, level.step, skirt);
                let mid = (lo + hi).as_vec2() * 0.5 * map.cell_size + map.origin;
                let y = map.sample(((lo.x + hi.x) / 2).min(map.width - 1), ((lo.y + hi.y) / 2).min(map.depth - 1));
                let y = if y.is_nan() { map.height_range().0 } else { y };
                let centre = Vec3::new(mid.x, y, mid.y);
                commands.spawn((
                    TerrainChunk { centre, range: level.range.unwrap_or((0.0, f32::INFINITY)), cells: level.cells, step: level.step, skirt },
                    Mesh3d(meshes.add(chunk)),
                    MeshMaterial3d(material.clone()),
                    ChildOf(entity),
                ));
            }
        }
        info!("terrain ready: {} × {} samples, cell {} m", map.width, map.depth, map.cell_size);
        break;
    }
}
