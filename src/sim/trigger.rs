//! Triggers: zones armed until play releases them, by a message or a blast that also pushes the
//! snow.

use bevy::prelude::*;

use super::layout::Blast;
use super::spawn::{ReleaseZone, Released, zone_placement};
use crate::coupling::SnowCollider;

/// Keeps a [`super::spawn::ReleaseZone`] from releasing at spawn, and again after a reset: it
/// waits for a [`TriggerRelease`], a [`SnowBlast`] that reaches it, or a body over it with
/// [`ReleaseOnEntry`]. The marker stays: it is how the zone is triggered, not whether it has
/// released ([`Released`] says that).
#[derive(Component, Reflect, Clone, Copy, Debug, Default)]
#[reflect(Component)]
pub struct Armed;

/// Makes an [`Armed`] zone release when a body the snow sees (an entity with a [`SnowCollider`])
/// stands over its outline: the body's origin, horizontally, inside it.
#[derive(Component, Reflect, Clone, Copy, Debug, Default)]
#[reflect(Component)]
pub struct ReleaseOnEntry;

/// The zones [`entry_triggers`] watches.
type WaitingForEntry = (With<Armed>, With<ReleaseOnEntry>, Without<Released>);

/// Sends a [`TriggerRelease`] for each armed, unreleased [`ReleaseOnEntry`] zone a body stands
/// over (runs before the zones are released, in the same frame).
pub(super) fn entry_triggers(
    zones: Query<(Entity, &ReleaseZone, Option<&GlobalTransform>), WaitingForEntry>,
    bodies: Query<&GlobalTransform, With<SnowCollider>>,
    mut triggers: MessageWriter<TriggerRelease>,
) {
    for (zone, shape, transform) in &zones {
        let place = zone_placement(transform);
        if bodies.iter().any(|b| shape.shape.contains(place.inverse_transform_point(b.translation().xz()))) {
            triggers.write(TriggerRelease { zone });
        }
    }
}

/// Releases a zone this frame: an armed one, or a spent one again (its slab is laid anew, for
/// snow that comes back between avalanches). Not a zone (despawned, say): a warning and a
/// [`TriggerRejected`], nothing else.
#[derive(Message, Clone, Copy, Debug)]
pub struct TriggerRelease {
    /// The zone's entity.
    pub zone: Entity,
}

/// An explosion in the snow this frame: every particle within `radius` of `center` gains
/// `impulse·(1 − d/radius)` N·s directed away from the centre (straight up at it), and every
/// [`Armed`] zone whose outline lies within `radius` of the centre, horizontally, releases (its
/// new snow is pushed too). Invalid values: a warning and a [`TriggerRejected`], nothing else.
#[derive(Message, Clone, Copy, Debug)]
pub struct SnowBlast {
    /// Centre (m, world).
    pub center: Vec3,
    /// Reach (m): finite, > 0.
    pub radius: f32,
    /// Impulse given to a particle at the centre (N·s): finite, ≥ 0.
    pub impulse: f32,
}

impl SnowBlast {
    /// The blast as the GPU takes it, if its values are valid.
    pub fn validate(&self) -> Result<Blast, TriggerError> {
        if !self.center.is_finite() {
            return Err(TriggerError::BadBlast { field: "center", value: format!("{}", self.center) });
        }
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(TriggerError::BadBlast { field: "radius", value: format!("{}", self.radius) });
        }
        if !(self.impulse.is_finite() && self.impulse >= 0.0) {
            return Err(TriggerError::BadBlast { field: "impulse", value: format!("{}", self.impulse) });
        }
        Ok(Blast { center_radius: self.center.extend(self.radius), impulse: self.impulse, _pad: [0; 3] })
    }
}

/// Why a trigger did nothing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TriggerError {
    /// The entity of a [`TriggerRelease`] has no `ReleaseZone`.
    #[error("entity {0} is not a release zone (despawned?)")]
    NotAZone(Entity),
    /// A [`SnowBlast`] value out of range.
    #[error("SnowBlast.{field} = {value}: the centre must be finite, the radius finite and > 0, the impulse finite and ≥ 0")]
    BadBlast {
        /// The field's name.
        field: &'static str,
        /// Its value, as written.
        value: String,
    },
}

/// Sent when a trigger is rejected (also logged).
#[derive(Message, Clone, Debug)]
pub struct TriggerRejected {
    /// Why.
    pub error: TriggerError,
}
