//! Where a frame's releases go, so that the slots of removed particles are used again.

use std::collections::VecDeque;

use bevy::prelude::*;

/// Slots of the particle buffers in use, and the counts that say which are free.
///
/// After each substep's sort the live particles fill the first slots and the removed ones follow;
/// a particle removed during a substep keeps its slot until the next sort. So every slot at or
/// past the live count of the last sort is free. The CPU path knows that count exactly; on the
/// GPU path the main world reads the removal counters back a few frames late, and counters taken
/// two or more frames before a release bound it safely: the last sort came after them, so at most
/// `released − removed` particles were live at it. New particles are written from there, over
/// removed ones, and the substeps cover the slots below [`ParticleSlots::in_use`] only.
#[derive(Resource, Clone, Debug, Default)]
pub struct ParticleSlots {
    /// Slots the substeps cover: every live particle lies below.
    pub in_use: u32,
    /// Particles released since the last reset.
    pub released: u64,
    /// This frame of the simulation (counted by the releases, from 1).
    pub frame: u32,
    /// Removal counters read back from the GPU since the last reset: (frame, removed), oldest first.
    removals: VecDeque<(u32, u64)>,
    /// The frame of the last reset.
    reset_frame: u32,
}

impl ParticleSlots {
    /// Counters kept: enough to hold one two frames old while newer ones arrive.
    const KEPT: usize = 8;

    /// Starts the next frame.
    pub fn next_frame(&mut self) {
        self.frame += 1;
    }

    /// Every particle removed this frame, before its releases.
    pub fn reset(&mut self) {
        *self = Self { frame: self.frame, reset_frame: self.frame, ..default() };
    }

    /// The GPU path takes over `in_use` live slots in the first slots (after a fault, on a new
    /// device whose counters go on from the CPU path's): releases are kept, counters read back
    /// before now are ignored.
    pub fn resume(&mut self, in_use: u32) {
        *self = Self { in_use, released: self.released, frame: self.frame, reset_frame: self.frame, ..default() };
    }

    /// Records the removal counters the GPU read back after the substeps of `frame`; `false`
    /// (and ignored) if taken before the last reset or before counters already recorded.
    pub fn removed_by(&mut self, frame: u32, removed: u64) -> bool {
        if frame < self.reset_frame || self.removals.back().is_some_and(|&(f, _)| f >= frame) {
            return false;
        }
        self.removals.push_back((frame, removed));
        if self.removals.len() > Self::KEPT {
            self.removals.pop_front();
        }
        true
    }

    /// The first slot this frame's releases may take on the GPU path: every particle live at the
    /// last sort lies below it.
    pub fn first_free_on_gpu(&self) -> u32 {
        let removed = self.removals.iter().rev().find(|&&(f, _)| f + 2 <= self.frame).map_or(0, |&(_, r)| r);
        self.released.saturating_sub(removed).min(self.in_use as u64) as u32
    }

    /// Particles live by the latest counters (exact on the CPU path; on the GPU path as of the
    /// latest readback, releases since included).
    pub fn live(&self, removed: u64) -> u64 {
        self.released.saturating_sub(removed)
    }
}
