//! Static obstacles on the terrain: trees (capsule trunks) and rocks (spheres, boxes), each a fixed
//! rapier body and a snow collider with a simple mesh.

use bevy::prelude::*;
use bevy_rapier3d::prelude::*;

use crate::coupling::{SnowCollider, SnowShape};
use crate::terrain::TerrainPlanes;

/// An obstacle to place with its base on the terrain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Obstacle {
    /// A trunk (a vertical capsule).
    Tree {
        /// Height (m).
        height: f32,
        /// Radius (m).
        radius: f32,
    },
    /// A boulder, sunk by a third into the ground.
    Rock {
        /// Radius (m).
        radius: f32,
    },
    /// A block resting on the ground.
    Block {
        /// Half extents (m).
        half_extents: Vec3,
        /// Turn about the vertical (rad).
        yaw: f32,
    },
}

impl Obstacle {
    /// Rapier collider, snow shape and local offset of the centre above the ground point.
    fn parts(&self) -> (Collider, SnowShape, Vec3, Quat) {
        match *self {
            Obstacle::Tree { height, radius } => {
                let half = (0.5 * height - radius).max(0.0);
                (Collider::capsule_y(half, radius), SnowShape::Capsule { half_height: half, radius }, Vec3::Y * 0.5 * height, Quat::IDENTITY)
            }
            Obstacle::Rock { radius } => (Collider::ball(radius), SnowShape::Sphere { radius }, Vec3::Y * radius / 3.0, Quat::IDENTITY),
            Obstacle::Block { half_extents: h, yaw } => {
                (Collider::cuboid(h.x, h.y, h.z), SnowShape::Cuboid { half_extents: h }, Vec3::Y * h.y * 0.9, Quat::from_rotation_y(yaw))
            }
        }
    }

    /// A mesh for the obstacle's body.
    pub fn mesh(&self) -> Mesh {
        match *self {
            Obstacle::Tree { height, radius } => Capsule3d::new(radius, (height - 2.0 * radius).max(0.0)).mesh().build(),
            Obstacle::Rock { radius } => Sphere::new(radius).mesh().ico(2).unwrap_or_else(|_| Sphere::new(radius).mesh().build()),
            Obstacle::Block { half_extents, .. } => Cuboid::from_size(half_extents * 2.0).mesh().build(),
        }
    }

    /// Spawns the obstacle with its base at the terrain under (x, z); `None` off the terrain.
    pub fn spawn(&self, commands: &mut Commands, planes: &TerrainPlanes, at: Vec2, look: Option<(Handle<Mesh>, Handle<StandardMaterial>)>) -> Option<Entity> {
        let ground = planes.height_at(at.x, at.y)?;
        let (collider, shape, offset, rotation) = self.parts();
        let mut e = commands.spawn((
            Name::new("obstacle"),
            Transform::from_translation(Vec3::new(at.x, ground, at.y) + offset).with_rotation(rotation),
            RigidBody::Fixed,
            collider,
            SnowCollider { shape, friction: 0.4, restitution: 0.1 },
        ));
        if let Some((mesh, material)) = look {
            e.insert((Mesh3d(mesh), MeshMaterial3d(material)));
        }
        Some(e.id())
    }
}
