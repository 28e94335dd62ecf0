//! The ice shelf: a slab on a cliff edge, pre-fractured into Voronoi slates held by breakable
//! joints (model.md §6, the paper's third scene).

use bevy::prelude::*;
use bevy_rapier3d::prelude::*;

use super::fracture::{SharedEdge, jittered_seeds, voronoi};
use super::joints::BreakableJoint;
use super::sequence::HeldSlate;
use crate::coupling::{SnowCollider, SnowImpulse, SnowShape};

/// Density of glacier ice (kg/m³).
pub const ICE_DENSITY: f32 = 917.0;

/// An ice slab to fracture and spawn. The slab's footprint is `size` (x, z) centred on `centre`'s
/// (x, z); its underside sits at `centre.y`, `thickness` thick, tilted by `tilt`.
#[derive(Reflect, Clone, Debug, PartialEq)]
pub struct IceShelf {
    /// Centre of the slab's underside (m).
    pub centre: Vec3,
    /// Footprint (m, x and z).
    pub size: Vec2,
    /// Thickness (m).
    pub thickness: f32,
    /// Rotation of the whole slab about `centre` (a slab resting on a sloping ledge).
    pub tilt: Quat,
    /// Number of slates (the paper: 232).
    pub slates: usize,
    /// Seed of the Voronoi fracture.
    pub seed: u64,
    /// A joint breaks when its force exceeds this (N).
    pub joint_strength: f32,
    /// A joint breaks when its torque exceeds this (N·m).
    pub joint_torque_strength: f32,
    /// Slates whose centre lies at world z below this start held (fixed, [`HeldSlate`]) until
    /// an [`super::IceSequence`] lets them go.
    pub hold_behind_z: Option<f32>,
    /// Coefficients of snow on ice.
    pub snow_friction: f32,
    /// Restitution of snow on ice.
    pub snow_restitution: f32,
}

impl Default for IceShelf {
    fn default() -> Self {
        Self {
            centre: Vec3::ZERO,
            size: Vec2::new(36.0, 14.0),
            thickness: 1.2,
            tilt: Quat::IDENTITY,
            slates: 232,
            seed: 1,
            joint_strength: 4.0e5,
            joint_torque_strength: 3.0e5,
            hold_behind_z: None,
            snow_friction: 0.1,
            snow_restitution: 0.05,
        }
    }
}

/// One slate of a shelf: its outline about its own centre of mass (x, z) and its place.
#[derive(Component, Reflect, Clone, Debug, PartialEq)]
#[reflect(Component)]
pub struct IceSlate {
    /// Index within its shelf.
    pub index: usize,
    /// Outline (m, x and z), counter-clockwise.
    pub outline: Vec<Vec2>,
    /// Half its thickness (m).
    pub half_thickness: f32,
}

/// The slates of one fractured slab, before spawning.
#[derive(Clone, Debug)]
pub struct FracturedShelf {
    /// `(slate, world transform)`.
    pub slates: Vec<(IceSlate, Transform)>,
    /// Joints between slates `a`, `b`: anchors in each slate's frame.
    pub joints: Vec<(usize, usize, Vec3, Vec3)>,
}

impl IceShelf {
    /// Fractures the slab (no ECS): Voronoi cells of jittered seeds, a joint at the middle of each
    /// shared edge.
    pub fn fracture(&self) -> FracturedShelf {
        let half = self.size * 0.5;
        let bounds = Rect::from_corners(-half, half);
        let seeds = jittered_seeds(bounds, self.slates.max(1), self.seed);
        let (cells, edges) = voronoi(bounds, &seeds);
        let h = 0.5 * self.thickness;
        let base = Transform::from_translation(self.centre).with_rotation(self.tilt);
        let mut centres = Vec::with_capacity(cells.len());
        let slates = cells
            .iter()
            .enumerate()
            .map(|(index, cell)| {
                let (_, c) = cell.area_centroid();
                centres.push(Vec3::new(c.x, h, c.y));
                let outline = cell.corners.iter().map(|p| *p - c).collect();
                let transform = base * Transform::from_xyz(c.x, h, c.y);
                (IceSlate { index, outline, half_thickness: h }, transform)
            })
            .collect();
        let joints = edges
            .iter()
            .map(|&SharedEdge { a, b, from, to }| {
                let mid = (from + to) * 0.5;
                let mid = Vec3::new(mid.x, h, mid.y);
                (a, b, mid - centres[a], mid - centres[b])
            })
            .collect();
        FracturedShelf { slates, joints }
    }

    /// Spawns the slates as rapier dynamic bodies with convex colliders, snow colliders and
    /// breakable fixed joints; returns the slate entities in index order.
    pub fn spawn(&self, commands: &mut Commands, mut mesh: impl FnMut(&IceSlate) -> Option<(Handle<Mesh>, Handle<StandardMaterial>)>) -> Vec<Entity> {
        let shelf = self.fracture();
        let entities: Vec<Entity> = shelf
            .slates
            .iter()
            .map(|(slate, transform)| {
                let mut e = commands.spawn((Name::new(format!("ice slate {}", slate.index)), *transform, slate.clone()));
                if let Some(shape) = SnowShape::prism(&slate.outline, slate.half_thickness) {
                    let collider = slate_collider(slate);
                    let held = self.hold_behind_z.is_some_and(|z| transform.translation.z < z);
                    e.insert((
                        if held { RigidBody::Fixed } else { RigidBody::Dynamic },
                        collider,
                        ColliderMassProperties::Density(ICE_DENSITY),
                        Velocity::default(),
                        ExternalImpulse::default(),
                        Sleeping::disabled(),
                        SnowCollider { shape, friction: self.snow_friction, restitution: self.snow_restitution },
                        SnowImpulse::default(),
                    ));
                    if held {
                        e.insert(HeldSlate);
                    }
                }
                if let Some((m, mat)) = mesh(slate) {
                    e.insert((Mesh3d(m), MeshMaterial3d(mat)));
                }
                e.id()
            })
            .collect();
        for &(a, b, anchor_a, anchor_b) in &shelf.joints {
            let mut joint = FixedJointBuilder::new().local_anchor1(anchor_a).local_anchor2(anchor_b).build();
            // Jointed neighbours share a face: contacts between them would fight the joint.
            joint.set_contacts_enabled(false);
            commands.spawn((
                ImpulseJoint::new(entities[a], joint),
                BreakableJoint { max_force: self.joint_strength, max_torque: self.joint_torque_strength },
                ChildOf(entities[b]),
            ));
        }
        entities
    }
}

/// Gap between neighbouring slates' rapier colliders (m), so slates touching only at a corner do
/// not start in contact.
pub const SLATE_GAP: f32 = 0.01;

/// The slate's rapier collider: the convex hull of its prism, inset by half [`SLATE_GAP`].
pub fn slate_collider(slate: &IceSlate) -> Collider {
    let h = slate.half_thickness;
    let reach = slate.outline.iter().map(|p| p.length()).fold(0.0, f32::max).max(1e-3);
    let inset = (1.0 - 0.5 * SLATE_GAP / reach).max(0.5);
    let points: Vec<Vec3> =
        slate.outline.iter().flat_map(|p| [Vec3::new(p.x, -h, p.y), Vec3::new(p.x, h, p.y)].map(|v| v * Vec3::new(inset, 1.0, inset))).collect();
    Collider::convex_hull(&points).unwrap_or_else(|| Collider::cuboid(0.5, h, 0.5))
}

/// A flat-shaded mesh of the slate's prism (top, bottom, sides).
pub fn slate_mesh(slate: &IceSlate) -> Mesh {
    use bevy::asset::RenderAssetUsages;
    use bevy::mesh::{Indices, PrimitiveTopology};
    let h = slate.half_thickness;
    let o = &slate.outline;
    let n = o.len();
    let (mut positions, mut normals, mut indices) = (Vec::new(), Vec::new(), Vec::new());
    let mut face = |corners: &[Vec3], normal: Vec3| {
        let first = positions.len() as u32;
        positions.extend(corners.iter().map(|c| c.to_array()));
        normals.extend(std::iter::repeat_n(normal.to_array(), corners.len()));
        for k in 1..corners.len() as u32 - 1 {
            indices.extend([first, first + k, first + k + 1]);
        }
    };
    let top: Vec<Vec3> = o.iter().map(|p| Vec3::new(p.x, h, p.y)).collect();
    let bottom: Vec<Vec3> = o.iter().rev().map(|p| Vec3::new(p.x, -h, p.y)).collect();
    face(&top, Vec3::Y);
    face(&bottom, Vec3::NEG_Y);
    for i in 0..n {
        let (a, b) = (o[i], o[(i + 1) % n]);
        let e = b - a;
        let normal = Vec3::new(-e.y, 0.0, e.x).normalize_or_zero();
        let quad = [Vec3::new(a.x, h, a.y), Vec3::new(a.x, -h, a.y), Vec3::new(b.x, -h, b.y), Vec3::new(b.x, h, b.y)];
        face(&quad, normal);
    }
    Mesh::new(PrimitiveTopology::TriangleList, RenderAssetUsages::default())
        .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
        .with_inserted_attribute(Mesh::ATTRIBUTE_NORMAL, normals)
        .with_inserted_indices(Indices::U32(indices))
}
