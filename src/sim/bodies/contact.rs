//! Particle–body contacts on the CPU: the twins of `bodies_velocity` and `bodies_project` in
//! bodies.wgsl, with the same order of operations.
//!
//! A particle touching a body gets the terrain's velocity response (model.md §5) relative to the
//! body's surface velocity `v_b + ω × r`: inward normal velocity removed (restitution e) and
//! Coulomb friction μ on the tangential part. What the particle gains, `m Δv`, the body loses: the
//! reaction is summed per body (linear, and angular about the centre of mass) in fixed point.

use std::sync::atomic::{AtomicI32, Ordering};

use bevy::math::{Vec3, Vec4Swizzles};

use super::layout::{BodyImpulse, GpuBody, SHAPE_CAPSULE, SHAPE_CONVEX, SHAPE_SPHERE, quantise};
use super::scene::BodyScene;
use crate::sim::response::{CONTACT_SKIN, normal_response};

/// Outward unit normal (world) and signed distance of `p` from the body's surface (twin of
/// `body_distance`). Convex shapes use the largest plane distance: exact inside and over faces,
/// conservative (a sharp, not rounded, offset) past edges and corners.
pub fn body_distance(b: &GpuBody, planes: &[bevy::math::Vec4], p: Vec3) -> (Vec3, f32) {
    let q = b.rotation();
    let local = q.inverse() * (p - b.position);
    let (n, d) = match b.shape {
        SHAPE_SPHERE => radial(local, b.radius),
        SHAPE_CAPSULE => radial(local - Vec3::Y * local.y.clamp(-b.half_height, b.half_height), b.radius),
        SHAPE_CONVEX => {
            let mut best = (Vec3::Y, f32::NEG_INFINITY);
            let first = b.first_plane as usize;
            for plane in planes.get(first..first + b.num_planes as usize).unwrap_or(&[]) {
                let d = plane.xyz().dot(local) - plane.w;
                if d > best.1 {
                    best = (plane.xyz(), d);
                }
            }
            (best.0, best.1 - b.radius)
        }
        _ => (Vec3::Y, f32::INFINITY),
    };
    (q * n, d)
}

fn radial(v: Vec3, radius: f32) -> (Vec3, f32) {
    let l = v.length();
    (if l > 0.0 { v / l } else { Vec3::Y }, l - radius)
}

/// Per-body impulse sums of the CPU path (the GPU's `body_impulses` atomics).
#[derive(Debug, Default)]
pub struct ImpulseSums(pub Vec<[AtomicI32; 8]>);

impl ImpulseSums {
    pub fn new(bodies: usize) -> Self {
        Self((0..bodies).map(|_| Default::default()).collect())
    }
    fn add(&self, body: usize, linear: Vec3, angular: Vec3, q: f32) {
        let Some(sum) = self.0.get(body) else { return };
        for (k, x) in linear.to_array().into_iter().chain(angular.to_array()).enumerate() {
            sum[k].fetch_add(quantise(x, q), Ordering::Relaxed);
        }
        sum[6].fetch_add(1, Ordering::Relaxed);
    }
    /// The sums as the GPU lays them out.
    pub fn take(self) -> Vec<BodyImpulse> {
        self.0
            .into_iter()
            .map(|s| {
                let v = s.map(AtomicI32::into_inner);
                BodyImpulse { linear: [v[0], v[1], v[2]], angular: [v[3], v[4], v[5]], contacts: v[6], _pad: 0 }
            })
            .collect()
    }
}

/// The bodies in the broad-phase column of `p` whose bounding sphere reaches within `r` of `p`.
fn near(scene: &BodyScene, p: Vec3, r: f32) -> impl Iterator<Item = (usize, &GpuBody)> {
    scene
        .candidates(p)
        .iter()
        .map(|&i| (i as usize, &scene.bodies[i as usize]))
        .filter(move |(_, b)| p.distance_squared(b.position) < (b.bound + r) * (b.bound + r))
}

/// Velocity response of a particle to every body it touches, in broad-phase order, adding each
/// dynamic body's reaction to `sums` (twin of `bodies_velocity`).
pub fn bodies_velocity(scene: &BodyScene, sums: &ImpulseSums, dt: f32, pos: Vec3, vel: Vec3, r: f32, inv_mass: f32) -> Vec3 {
    let mut v = vel;
    for (i, b) in near(scene, pos, r) {
        let (n, dist) = body_distance(b, &scene.planes, pos);
        if !(dist < r * CONTACT_SKIN) {
            continue;
        }
        let arm = pos - n * dist - b.position;
        let surface = b.linvel + b.angvel.cross(arm);
        let rel = v - surface;
        let vn = rel.dot(n);
        let mut vt = rel - vn * n;
        let (vn_out, impulse) = normal_response(vn, vn, dist - r, b.restitution, dt);
        let speed = vt.length();
        if speed > 0.0 {
            vt *= (speed - b.friction * impulse).max(0.0) / speed;
        }
        let next = vt + vn_out * n + surface;
        if b.is_dynamic() {
            let reaction = (v - next) / inv_mass;
            sums.add(i, reaction, arm.cross(reaction), scene.uniform.impulse_quantum);
        }
        v = next;
    }
    v
}

/// Pushes a particle out of every body it overlaps (twin of `bodies_project`).
pub fn bodies_project(scene: &BodyScene, pos: Vec3, r: f32) -> Vec3 {
    let mut c = pos;
    for (_, b) in near(scene, pos, r) {
        let (n, dist) = body_distance(b, &scene.planes, c);
        if dist < r {
            c += (r - dist) * n;
        }
    }
    c
}
