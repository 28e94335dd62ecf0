//! The avalanche terrain as a rapier heightfield, so slates and snow land on the same ground.

use bevy::prelude::*;
use bevy_rapier3d::prelude::*;

use crate::terrain::{AvalancheTerrain, Heightmap, TerrainPlanes};

/// The fixed rapier body holding the terrain's heightfield collider.
#[derive(Component, Debug)]
pub struct TerrainHeightfield {
    /// `TerrainPlanes::generation` it was built from.
    pub generation: u64,
}

/// The heightfield collider of `map` and where it goes: parry's heightfield is centred on its
/// origin, rows along z and columns along x, with the same cell diagonal as the collision planes.
pub fn heightfield(map: &Heightmap) -> (Collider, Transform) {
    let (w, d) = (map.width as usize, map.depth as usize);
    let mut heights = Vec::with_capacity(w * d);
    for ix in 0..w {
        for iz in 0..d {
            // Parry's heightfield has no holes: samples without data lie at the lowest height.
            let h = map.heights[iz * w + ix];
            heights.push(if h.is_nan() { map.height_range().0 } else { h });
        }
    }
    let size = map.size();
    let collider = Collider::heightfield(heights, d, w, Vec3::new(size.x, 1.0, size.y));
    let centre = map.origin + size * 0.5;
    (collider, Transform::from_xyz(centre.x, 0.0, centre.y))
}

/// Rebuilds the heightfield whenever the terrain's collision planes are rebuilt.
pub fn sync_heightfield(
    mut commands: Commands,
    planes: Option<Res<TerrainPlanes>>,
    terrains: Query<&AvalancheTerrain>,
    maps: Res<Assets<Heightmap>>,
    existing: Query<(Entity, &TerrainHeightfield)>,
) {
    let Some(planes) = planes else { return };
    if existing.iter().any(|(_, h)| h.generation == planes.generation) {
        return;
    }
    let Some(map) = terrains.iter().find_map(|t| maps.get(&t.heightmap)) else { return };
    for (entity, _) in &existing {
        commands.entity(entity).despawn();
    }
    let (collider, transform) = heightfield(map);
    commands.spawn((
        Name::new("terrain heightfield"),
        TerrainHeightfield { generation: planes.generation },
        RigidBody::Fixed,
        collider,
        Friction::coefficient(0.4),
        transform,
    ));
}
