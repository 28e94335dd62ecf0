//! Gameplay events of bodies in the snow: when the snow starts and stops pushing a body.

use bevy::prelude::*;

use super::SnowImpulse;

/// Opts a body into [`SnowContactStarted`] and [`SnowContactEnded`], as rapier's `ActiveEvents`
/// does for collisions. Its impulses are summed (it comes with a [`SnowImpulse`]; a kinematic
/// body may ignore them), and each delivery of them decides: a contact starts when the linear
/// impulse received since the last delivery exceeds `threshold`, and ends at the first delivery
/// with no particle contact at all. Deliveries come every frame on the CPU path and a frame or two
/// late, about every frame, on the GPU path.
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq)]
#[reflect(Component)]
#[require(SnowImpulse)]
pub struct SnowContactEvents {
    /// Linear impulse (N·s) one delivery must carry to start a contact; ≥ 0.
    pub threshold: f32,
    /// Whether a contact is under way.
    pub touching: bool,
    /// Largest impulse of one delivery during the contact (N·s).
    pub peak: f32,
    /// The body's impulse and contact totals at the last delivery.
    seen: (Vec3, u64),
}

impl SnowContactEvents {
    /// Events for contacts whose impulse exceeds `threshold` N·s.
    pub fn new(threshold: f32) -> Self {
        Self { threshold, touching: false, peak: 0.0, seen: (Vec3::ZERO, 0) }
    }
}

impl Default for SnowContactEvents {
    fn default() -> Self {
        Self::new(0.0)
    }
}

/// The snow began pushing `entity` with `impulse` N·s (the first delivery over the threshold).
#[derive(Message, Clone, Copy, Debug, PartialEq)]
pub struct SnowContactStarted {
    /// The body.
    pub entity: Entity,
    /// Linear impulse of that delivery (N·s).
    pub impulse: f32,
}

/// The snow stopped touching `entity`; `peak_impulse` is the largest delivery of the contact.
#[derive(Message, Clone, Copy, Debug, PartialEq)]
pub struct SnowContactEnded {
    /// The body.
    pub entity: Entity,
    /// Largest linear impulse of one delivery during the contact (N·s).
    pub peak_impulse: f32,
}

/// Counts impulse deliveries, so the events are decided once per delivery.
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct ImpulseDeliveries(pub u64);

/// Turns each delivery's impulses into contact events for the bodies that opted in; a body that
/// opts in later starts from its totals then (what it received before is no contact of its own).
pub(super) fn contact_events(
    deliveries: Res<ImpulseDeliveries>,
    mut last: Local<u64>,
    mut bodies: Query<(Entity, &SnowImpulse, &mut SnowContactEvents)>,
    mut started: MessageWriter<SnowContactStarted>,
    mut ended: MessageWriter<SnowContactEnded>,
) {
    for (_, impulse, mut events) in &mut bodies {
        if events.is_added() {
            events.seen = (impulse.total_linear, impulse.contacts);
        }
    }
    if deliveries.0 == *last {
        return;
    }
    *last = deliveries.0;
    for (entity, impulse, mut events) in &mut bodies {
        let (total, contacts) = events.seen;
        let delivered = (impulse.total_linear - total).length();
        let touched = impulse.contacts > contacts;
        events.seen = (impulse.total_linear, impulse.contacts);
        if !events.touching && delivered > events.threshold {
            events.touching = true;
            events.peak = delivered;
            started.write(SnowContactStarted { entity, impulse: delivered });
        } else if events.touching && touched {
            events.peak = events.peak.max(delivered);
        } else if events.touching {
            events.touching = false;
            ended.write(SnowContactEnded { entity, peak_impulse: events.peak });
        }
    }
}
