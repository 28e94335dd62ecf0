//! The velocity response of a contact with a surface, shared by the terrain (cpu.rs) and the
//! rigid bodies (bodies/contact.rs): a leaf, so neither imports the other.
//!
//! Internal, hidden from the documentation: the building blocks this crate's tests, benchmark and
//! scenario runner drive directly; not a stable API.

pub use crate::compute::constants::CONTACT_SKIN;

/// Normal part of a contact response (Eq. 14): the inward speed allowed this substep is just enough
/// to close a remaining `gap`, or, touching, the restitution bounce of the `approach` speed (the
/// normal speed before this substep's accelerations: a resting particle does not bounce, so it
/// cannot chatter down a slope). Returns the outgoing normal speed and the normal speed change
/// (twin of `normal_response` in terrain.wgsl).
#[inline]
pub fn normal_response(vn: f32, approach: f32, gap: f32, restitution: f32, dt: f32) -> (f32, f32) {
    let close = gap.max(0.0) / dt;
    if vn < -close {
        let out = if gap > 0.0 { -close } else { restitution * (-approach).max(0.0) };
        (out, out - vn)
    } else {
        (vn, 0.0)
    }
}
