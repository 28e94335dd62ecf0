//! The granular law's history on the GPU: a [`ParticleHistory`] per slot, in two orders that the
//! step ping-pongs (it reads one and writes the other in the new order). Where one order of a
//! capacity's history is larger than a binding, each order is kept in two pages of half the
//! slots, each its own binding (2²¹ slots at wgpu's default 128 MiB a binding): the step compiled
//! for pages (`Kernels::paged_step`) picks a slot's page by its index, which is the same for
//! nearly every thread of a workgroup; the step without pages binds a placeholder as the second
//! page and never reads it (a branch between pages at every access made lavapipe's granular step
//! a quarter slower).

use std::ops::Range;

use bytemuck::cast_slice;

use super::super::layout::ParticleHistory;
use crate::compute::{GpuReadError, read_buffer_blocking, storage};

/// Bytes of one slot's history in one order.
pub const ENTRY_BYTES: u64 = std::mem::size_of::<ParticleHistory>() as u64;

/// The slots of the first page of `capacity` slots' history where a binding holds `max_binding`
/// bytes: all of them where they fit one binding, else half (rounded up).
pub fn page_slots(capacity: u32, max_binding: u64) -> u32 {
    if capacity as u64 * ENTRY_BYTES <= max_binding { capacity } else { capacity.div_ceil(2) }
}

/// The history's buffers: `pages[order][page]`, one entry per slot once allocated (one entry
/// each until then), and the slots still to be emptied.
pub struct GpuHistory {
    pages: [[wgpu::Buffer; 2]; 2],
    /// Slots in each order's first page; the second holds the others (one placeholder entry
    /// where there are none).
    first_page: u32,
    allocated: bool,
    /// Slots whose history must be emptied before the next substep (new particles), or all of
    /// them (the contact law changed).
    stale: Option<Range<u32>>,
}

impl GpuHistory {
    /// Placeholders of one slot, to bind before the granular law is first used.
    pub fn placeholder(device: &wgpu::Device) -> Self {
        Self { pages: Self::buffers(device, 1, 1), first_page: 1, allocated: false, stale: None }
    }

    fn buffers(device: &wgpu::Device, slots: u32, first_page: u32) -> [[wgpu::Buffer; 2]; 2] {
        let page = |label: &str, slots: u32| storage(device, label, slots.max(1) as u64 * ENTRY_BYTES, wgpu::BufferUsages::empty());
        let order = |name: &str| {
            [
                page(&format!("avalanche granular history {name}"), first_page),
                page(&format!("avalanche granular history {name}, second page"), slots - first_page),
            ]
        };
        [order("a"), order("b")]
    }

    /// Gives every one of `slots` an (empty) entry, in pages of [`page_slots`]; the caller has
    /// checked that a page fits a binding.
    pub fn allocate(&mut self, device: &wgpu::Device, slots: u32, max_binding: u64) {
        self.first_page = page_slots(slots, max_binding);
        self.pages = Self::buffers(device, slots, self.first_page);
        self.allocated = true;
        self.stale = Some(0..slots);
    }

    /// Whether each slot has an entry.
    pub fn is_allocated(&self) -> bool {
        self.allocated
    }

    /// Whether the slots' history lies in two pages (only the paged step reads it).
    pub fn is_paged(&self, slots: u32) -> bool {
        self.allocated && self.first_page < slots
    }

    /// The pages of `order` (`array<ParticleHistory>` each, the first page's slots, then the
    /// others).
    pub fn pages(&self, order: usize) -> &[wgpu::Buffer; 2] {
        &self.pages[order]
    }

    /// Marks the history of `slots` for emptying before the next substep (nothing to empty before
    /// it is allocated, which empties all of it).
    pub fn mark_stale(&mut self, slots: Range<u32>) {
        if !self.allocated {
            return;
        }
        self.stale = Some(match self.stale.take() {
            Some(r) => r.start.min(slots.start)..r.end.max(slots.end),
            None => slots,
        });
    }

    /// Each page's part of `slots`: (page, its first slot, the part as entries of the page).
    fn in_pages(&self, slots: Range<u32>) -> [(usize, u64, Range<u64>); 2] {
        let split = self.first_page;
        let part = |r: Range<u32>, first: u32| (first as u64, r.start.saturating_sub(first) as u64..r.end.saturating_sub(first) as u64);
        let (lower, upper) = (part(slots.start.min(split)..slots.end.min(split), 0), part(slots.start.max(split)..slots.end.max(split), split));
        [(0, lower.0, lower.1), (1, upper.0, upper.1)]
    }

    /// Writes the history of slots `0..history.len()` in `order`, so that they keep it instead of
    /// starting empty (nothing before it is allocated).
    pub fn write(&mut self, queue: &wgpu::Queue, order: usize, history: &[ParticleHistory]) {
        if !self.allocated || history.is_empty() {
            return;
        }
        let n = history.len() as u32;
        for (page, first, r) in self.in_pages(0..n) {
            if !r.is_empty() {
                let slots = (first + r.start) as usize..(first + r.end) as usize;
                queue.write_buffer(&self.pages[order][page], r.start * ENTRY_BYTES, cast_slice(&history[slots]));
            }
        }
        // Only what lies beyond the written slots is still to be emptied.
        self.stale = self.stale.take().map(|r| r.start.max(n)..r.end).filter(|r| r.start < r.end);
    }

    /// Empties the stale slots below `capacity` in `order` (before a substep reads it).
    pub fn clear_stale(&mut self, encoder: &mut wgpu::CommandEncoder, order: usize, capacity: u32) {
        let Some(stale) = self.stale.take() else { return };
        for (page, _, r) in self.in_pages(stale.start..stale.end.min(capacity)) {
            if !r.is_empty() {
                encoder.clear_buffer(&self.pages[order][page], r.start * ENTRY_BYTES, Some((r.end - r.start) * ENTRY_BYTES));
            }
        }
    }

    /// The history of slots `0..slots` in `order` as the buffers hold it (waits for the GPU).
    pub fn read(&self, device: &wgpu::Device, queue: &wgpu::Queue, order: usize, slots: u32) -> Result<Vec<ParticleHistory>, GpuReadError> {
        let mut history = Vec::with_capacity(slots as usize);
        for (page, _, r) in self.in_pages(0..slots) {
            if !r.is_empty() {
                let bytes = read_buffer_blocking(device, queue, &self.pages[order][page], r.end * ENTRY_BYTES)?;
                history.extend_from_slice(&bytemuck::pod_collect_to_vec::<u8, ParticleHistory>(&bytes)[r.start as usize..]);
            }
        }
        Ok(history)
    }
}
