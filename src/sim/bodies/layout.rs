//! GPU mirrors of the rigid bodies the particles collide with. Each `#[repr(C)]` struct has a WGSL
//! twin in `bodies.wgsl`; the test `layouts_match_wgsl` compares sizes and offsets.

use bevy::math::{Quat, Vec3, Vec4};
use bytemuck::{Pod, Zeroable};

pub use crate::compute::constants::{BODY_DYNAMIC, MAX_CONTACT_QUANTA, SHAPE_CAPSULE, SHAPE_CONVEX, SHAPE_SPHERE};

/// [`GpuBody::shape`]: an empty slot, ignored by the particles.
pub const SHAPE_NONE: u32 = 0;

/// One rigid body as the particles see it: 96 bytes. Pose and velocities are those at the start
/// of the frame; the body's origin is its centre of mass.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuBody {
    /// Centre of mass, world space (m).
    pub position: Vec3,
    /// One of `SHAPE_*`.
    pub shape: u32,
    /// Body-to-world rotation (unit quaternion, xyzw).
    pub rotation: Vec4,
    /// Linear velocity (m/s).
    pub linvel: Vec3,
    /// Radius of a sphere about `position` that holds the whole shape (m).
    pub bound: f32,
    /// Angular velocity (rad/s, world axes).
    pub angvel: Vec3,
    /// Sphere or capsule radius, or the rounding of a convex shape (m).
    pub radius: f32,
    /// Capsule half height (m).
    pub half_height: f32,
    pub first_plane: u32,
    pub num_planes: u32,
    /// `BODY_*` bits.
    pub flags: u32,
    /// Coulomb friction coefficient of snow on the body.
    pub friction: f32,
    /// Normal restitution of snow on the body, in [0, 1).
    pub restitution: f32,
    pub _pad: [f32; 2],
}

impl GpuBody {
    pub fn rotation(&self) -> Quat {
        Quat::from_vec4(self.rotation)
    }
    pub fn is_dynamic(&self) -> bool {
        self.flags & BODY_DYNAMIC != 0
    }
}

/// Constants of the particle–body contacts (one uniform, 32 bytes).
///
/// The broad phase is a grid of `broad_dims` columns (x, z) of `broad_cell` metres from
/// `broad_origin`, covering where the bodies can reach (zero columns without bodies);
/// `body_broad[2·c]` and `[2·c + 1]` are the start and count of column `c`'s body indices, stored
/// after the `2·broad_dims.x·broad_dims.y` range words.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct CouplingUniform {
    pub broad_origin: [f32; 2],
    pub broad_cell: f32,
    pub num_bodies: u32,
    pub broad_dims: [u32; 2],
    /// Fixed-point step of the impulse sums (N·s, and N·m·s for the angular part).
    pub impulse_quantum: f32,
    pub _pad: u32,
}

/// The impulse the snow gave one body, in fixed point (`CouplingUniform::impulse_quantum`), summed
/// with integer atomics so the total does not depend on the order of contacts: 32 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct BodyImpulse {
    /// Linear impulse on the body.
    pub linear: [i32; 3],
    /// Angular impulse about the body's centre of mass.
    pub angular: [i32; 3],
    /// Particle contacts (per substep) that touched the body.
    pub contacts: i32,
    pub _pad: i32,
}

impl BodyImpulse {
    /// Adds `more` per slot into `sums`, growing it to fit (wrapping, as the GPU's atomics do).
    pub fn accumulate(sums: &mut Vec<BodyImpulse>, more: &[BodyImpulse]) {
        if sums.len() < more.len() {
            sums.resize(more.len(), BodyImpulse::default());
        }
        for (a, b) in sums.iter_mut().zip(more) {
            for k in 0..3 {
                a.linear[k] = a.linear[k].wrapping_add(b.linear[k]);
                a.angular[k] = a.angular[k].wrapping_add(b.angular[k]);
            }
            a.contacts = a.contacts.wrapping_add(b.contacts);
        }
    }

    /// `(linear N·s, angular N·m·s)` for a quantum `q`.
    pub fn to_world(&self, q: f32) -> (Vec3, Vec3) {
        let v = |a: [i32; 3]| Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32) * q;
        (v(self.linear), v(self.angular))
    }
}

/// Quantises one impulse component (twin of `quantise` in bodies.wgsl).
#[inline]
pub fn quantise(x: f32, q: f32) -> i32 {
    (x / q).round().clamp(-MAX_CONTACT_QUANTA, MAX_CONTACT_QUANTA) as i32
}
