//! Stable body slots: the index of a body's GPU mirror and of its impulse sum.

use bevy::platform::collections::HashMap;
use bevy::prelude::*;

/// Which entity owns each body slot. A freed slot is reused only after an impulse readout copied
/// after the free has been delivered, so a late sum never reaches the slot's next owner.
#[derive(Resource, Default, Debug)]
pub struct BodySlots {
    owners: Vec<Option<Entity>>,
    of: HashMap<Entity, u32>,
    /// `(slot, frame freed)`, oldest first.
    cooling: Vec<(u32, u32)>,
    free: Vec<u32>,
}

impl BodySlots {
    /// The entity's slot, assigning one on first sight.
    pub fn assign(&mut self, entity: Entity) -> u32 {
        if let Some(&slot) = self.of.get(&entity) {
            return slot;
        }
        let slot = self.free.pop().unwrap_or_else(|| {
            self.owners.push(None);
            self.owners.len() as u32 - 1
        });
        self.owners[slot as usize] = Some(entity);
        self.of.insert(entity, slot);
        slot
    }

    /// Frees `entity`'s slot; it is reused only after the impulses of `frame` are in.
    pub fn free(&mut self, entity: Entity, frame: u32) {
        if let Some(slot) = self.of.remove(&entity) {
            self.owners[slot as usize] = None;
            self.cooling.push((slot, frame));
        }
    }

    /// A readout copied in `frame` was delivered: slots freed before it may be reused.
    pub fn delivered(&mut self, frame: u32) {
        let (ready, cooling): (Vec<_>, Vec<_>) = self.cooling.drain(..).partition(|&(_, freed)| freed < frame);
        self.cooling = cooling;
        self.free.extend(ready.into_iter().map(|(slot, _)| slot));
    }

    /// The entity in `slot`, if any.
    pub fn entity(&self, slot: u32) -> Option<Entity> {
        self.owners.get(slot as usize).copied().flatten()
    }

    /// Slots in use or cooling (the length of the frame's body array).
    pub fn len(&self) -> usize {
        self.owners.len()
    }

    /// Whether no body holds a slot.
    pub fn is_empty(&self) -> bool {
        self.owners.is_empty()
    }
}
