//! The rigid bodies as the simulation sees them (both paths): their GPU mirrors and WGSL
//! kernels, the column broad phase, the CPU twin of the contacts, this frame's scene as input and
//! the impulse sums as output. The ECS side (which entities are bodies, where impulses go) is
//! [`crate::coupling`]'s.
//!
//! Internal, hidden from the documentation: the building blocks this crate's tests, benchmark and
//! scenario runner drive directly; not a stable API.

pub mod contact;
pub mod layout;
pub mod scene;

use std::sync::{Arc, Mutex};

use bevy::prelude::*;

use layout::BodyImpulse;
use scene::BodyScene;

/// The WGSL of the body contacts, a part of the step kernel.
pub const BODIES_WGSL: &str = include_str!("bodies.wgsl");

/// The bodies of this frame, in slot order, as both simulation paths read them.
#[derive(Resource, Clone, Default, Deref)]
pub struct FrameBodies(pub Arc<BodyScene>);

/// Impulse sums read back from the GPU, with the frame their copy was made in.
#[derive(Clone, Debug, Default)]
pub struct ImpulseReadout {
    pub impulses: Vec<BodyImpulse>,
    pub frame: u32,
}

/// Mailbox for the GPU's impulse readbacks (shared by both worlds). Readouts that arrive before
/// the main world takes them are merged, so no impulse is lost.
#[derive(Resource, Clone, Default)]
pub struct ImpulseChannel(pub Arc<Mutex<Option<ImpulseReadout>>>);

impl ImpulseChannel {
    pub fn deliver(&self, readout: ImpulseReadout) {
        let mut slot = self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        match slot.as_mut() {
            Some(pending) => {
                BodyImpulse::accumulate(&mut pending.impulses, &readout.impulses);
                pending.frame = readout.frame;
            }
            None => *slot = Some(readout),
        }
    }
}
