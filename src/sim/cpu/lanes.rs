//! Four contacts at once: the paper's law in SIMD lanes (glam's `Vec4`, one contact a lane), for
//! the pair pass. Each lane does the IEEE operations of [`super::contact_force`], in the same
//! order (sums left to right, dots as x² + y², then + z², no fused multiply-add), so a lane gives
//! its bits. (The granular law's contact, three lanes wide in `Vec3A` already and bound by its
//! history lookups, took more instructions this way, not fewer.)

use bevy::math::{BVec4A, Mat4, Vec3A, Vec4};

use crate::sim::layout::{Particle, SimUniform};

/// Three coordinates of four vectors, a lane each.
#[derive(Clone, Copy)]
struct Lanes3 {
    x: Vec4,
    y: Vec4,
    z: Vec4,
}

impl Lanes3 {
    /// xyz of four vectors, a lane each, and their w.
    #[inline]
    fn of([a, b, c, d]: [Vec4; 4]) -> (Self, Vec4) {
        let t = Mat4::from_cols(a, b, c, d).transpose();
        (Self { x: t.x_axis, y: t.y_axis, z: t.z_axis }, t.w_axis)
    }

    /// The four vectors, zero where `mask` is clear.
    #[inline]
    fn unpack(self, mask: BVec4A) -> [Vec3A; 4] {
        let pick = |v: Vec4| Vec4::select(mask, v, Vec4::ZERO);
        let t = Mat4::from_cols(pick(self.x), pick(self.y), pick(self.z), Vec4::ZERO).transpose();
        [t.x_axis, t.y_axis, t.z_axis, t.w_axis].map(Vec3A::from_vec4)
    }

    #[inline]
    fn dot(self, o: Self) -> Vec4 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    #[inline]
    fn scale(self, s: Vec4) -> Self {
        Self { x: self.x * s, y: self.y * s, z: self.z * s }
    }

    #[inline]
    fn div(self, s: Vec4) -> Self {
        Self { x: self.x / s, y: self.y / s, z: self.z / s }
    }

    #[inline]
    fn add(self, o: Self) -> Self {
        Self { x: self.x + o.x, y: self.y + o.y, z: self.z + o.z }
    }

    #[inline]
    fn sub(self, o: Self) -> Self {
        Self { x: self.x - o.x, y: self.y - o.y, z: self.z - o.z }
    }
}

/// [`super::contact_force`] on `a[i]` from `b[i]`, for four pairs.
#[inline]
pub fn contact_forces(u: &SimUniform, a: [&Particle; 4], b: [&Particle; 4]) -> [Vec3A; 4] {
    let (pa, ra) = Lanes3::of(a.map(|p| p.pos_radius));
    let (va, _) = Lanes3::of(a.map(|p| p.vel_inv_mass));
    let (pb, rb) = Lanes3::of(b.map(|p| p.pos_radius));
    let (vb, _) = Lanes3::of(b.map(|p| p.vel_inv_mass));
    let d = pa.sub(pb);
    let dist2 = d.dot(d);
    let reach = ra + rb;
    let touching = dist2.cmplt(reach * reach) & dist2.cmpgt(Vec4::splat(1e-12));
    let dist = dist2.sqrt();
    let n = d.div(dist);
    let dv = vb.sub(va);
    let dv_t = dv.sub(n.scale(dv.dot(n)));
    let normal = n.scale(Vec4::splat(u.spring) * (reach - dist));
    let force = normal.add(dv.scale(Vec4::splat(u.damping))).add(dv_t.scale(Vec4::splat(u.shear))).sub(d.scale(Vec4::splat(u.attraction)));
    force.unpack(touching)
}
