//! Authoring shapes of the bodies in the snow, and their GPU form.

use bevy::prelude::*;

use crate::sim::bodies::layout::{GpuBody, SHAPE_CAPSULE, SHAPE_CONVEX, SHAPE_SPHERE};

/// A body's shape in its local frame (metres), origin at the centre of mass.
#[derive(Reflect, Clone, Debug, PartialEq)]
pub enum SnowShape {
    /// A sphere about the origin.
    Sphere {
        /// Radius (m).
        radius: f32,
    },
    /// Along the local y axis: a segment of `2·half_height` swept by `radius` (a tree trunk).
    Capsule {
        /// Half the length of the axis segment along local y (m).
        half_height: f32,
        /// Radius (m).
        radius: f32,
    },
    /// A box about the origin.
    Cuboid {
        /// Half extents along local x, y, z (m).
        half_extents: Vec3,
    },
    /// The intersection of half-spaces `n̂·x ≤ d`, given as `(n̂, d)` with unit `n̂`, holding the
    /// points `corners` (which set the bounding sphere).
    Convex {
        /// Face planes (outward unit normal, offset m), the hull's half-spaces.
        planes: Vec<Vec4>,
        /// Corners, for bounds and the broad phase.
        corners: Vec<Vec3>,
    },
}

impl SnowShape {
    /// A vertical prism: the convex polygon `outline` (x, z; counter-clockwise seen from +y, about
    /// the origin) from `y = −half_thickness` to `+half_thickness`. `None` if the outline is not a
    /// convex polygon of at least three distinct corners.
    pub fn prism(outline: &[Vec2], half_thickness: f32) -> Option<Self> {
        let n = outline.len();
        if n < 3 || !(half_thickness > 0.0) {
            return None;
        }
        // Twice the signed area in (x, z): negative for counter-clockwise seen from +y.
        let area2: f32 = (0..n).map(|i| outline[i].perp_dot(outline[(i + 1) % n])).sum();
        if !(area2 < -1e-6) {
            return None;
        }
        let mut planes = vec![Vec4::new(0.0, 1.0, 0.0, half_thickness), Vec4::new(0.0, -1.0, 0.0, half_thickness)];
        for i in 0..n {
            let (a, b) = (outline[i], outline[(i + 1) % n]);
            let edge = b - a;
            // Outward normal of a counter-clockwise (seen from +y) edge in the xz plane.
            let normal = Vec3::new(-edge.y, 0.0, edge.x).normalize_or_zero();
            if normal == Vec3::ZERO {
                return None;
            }
            let d = normal.dot(Vec3::new(a.x, 0.0, a.y));
            let c = outline[(i + 2) % n];
            if normal.dot(Vec3::new(c.x, 0.0, c.y)) > d + 1e-5 {
                return None;
            }
            planes.push(normal.extend(d));
        }
        let corners = outline.iter().flat_map(|p| [Vec3::new(p.x, -half_thickness, p.y), Vec3::new(p.x, half_thickness, p.y)]).collect();
        Some(Self::Convex { planes, corners })
    }

    /// Every size finite and non-negative, every plane finite with a non-zero normal.
    pub fn is_valid(&self) -> bool {
        let size = |v: f32| v.is_finite() && v >= 0.0;
        match self {
            Self::Sphere { radius } => size(*radius),
            Self::Capsule { half_height, radius } => size(*half_height) && size(*radius),
            Self::Cuboid { half_extents } => half_extents.to_array().into_iter().all(size),
            Self::Convex { planes, corners } => {
                !planes.is_empty() && planes.iter().all(|p| p.is_finite() && p.truncate().length_squared() > 0.0) && corners.iter().all(|c| c.is_finite())
            }
        }
    }

    /// The GPU mirror's shape fields; a convex shape appends its planes to `planes`.
    pub fn gpu_body(&self, planes: &mut Vec<Vec4>) -> GpuBody {
        let mut b = GpuBody::default();
        match self {
            Self::Sphere { radius } => {
                b.shape = SHAPE_SPHERE;
                b.radius = radius.max(0.0);
                b.bound = b.radius;
            }
            Self::Capsule { half_height, radius } => {
                b.shape = SHAPE_CAPSULE;
                b.radius = radius.max(0.0);
                b.half_height = half_height.max(0.0);
                b.bound = b.half_height + b.radius;
            }
            Self::Cuboid { half_extents } => {
                let h = half_extents.max(Vec3::ZERO);
                b.shape = SHAPE_CONVEX;
                b.first_plane = planes.len() as u32;
                b.num_planes = 6;
                for axis in [Vec3::X, Vec3::Y, Vec3::Z] {
                    let d = axis.dot(h);
                    planes.extend([axis.extend(d), (-axis).extend(d)]);
                }
                b.bound = h.length();
            }
            Self::Convex { planes: own, corners } => {
                b.shape = SHAPE_CONVEX;
                b.first_plane = planes.len() as u32;
                b.num_planes = own.len() as u32;
                planes.extend(own.iter().map(|p| p.truncate().normalize_or_zero().extend(p.w)));
                b.bound = corners.iter().map(|c| c.length()).fold(0.0, f32::max);
            }
        }
        b
    }
}
