//! Non-blocking GPU → CPU copies: copy into a staging buffer during the frame, map it after the
//! submit, hand the bytes over frames later. One copy is in flight at a time.

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

enum Stage<M> {
    Idle,
    Copied {
        bytes: u64,
        meta: M,
    },
    /// `status`: 0 while mapping, 1 when mapped, 2 when mapping failed.
    Mapping {
        bytes: u64,
        meta: M,
        status: Arc<AtomicU8>,
    },
}

/// A staging buffer and where its copy stands. `M` travels with the copy (what it holds).
pub struct StagedReadback<M> {
    label: &'static str,
    staging: Option<wgpu::Buffer>,
    stage: Stage<M>,
}

impl<M> StagedReadback<M> {
    pub fn new(label: &'static str) -> Self {
        Self { label, staging: None, stage: Stage::Idle }
    }

    /// No copy in flight: [`StagedReadback::begin`] may start one.
    pub fn is_idle(&self) -> bool {
        matches!(self.stage, Stage::Idle)
    }

    /// Forgets any copy in flight and the staging buffer.
    pub fn clear(&mut self) {
        self.staging = None;
        self.stage = Stage::Idle;
    }

    /// A staging buffer of at least `bytes` (allocated with `reserve` bytes when it must grow);
    /// record copies into it, then call [`StagedReadback::copied`]. `None` while a copy is in flight.
    pub fn begin(&mut self, device: &wgpu::Device, bytes: u64, reserve: u64) -> Option<&wgpu::Buffer> {
        if !self.is_idle() {
            return None;
        }
        if self.staging.as_ref().is_none_or(|b| b.size() < bytes) {
            self.staging = Some(device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(self.label),
                size: reserve.max(bytes).next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
        }
        self.staging.as_ref()
    }

    /// The copies recorded after [`StagedReadback::begin`] fill `bytes` bytes described by `meta`.
    pub fn copied(&mut self, bytes: u64, meta: M) {
        self.stage = Stage::Copied { bytes, meta };
    }

    /// After the frame's submit: starts mapping a fresh copy, or reads a mapped one with `read`.
    pub fn poll<R>(&mut self, read: impl FnOnce(&[u8], M) -> R) -> Option<R> {
        let staging = self.staging.as_ref()?;
        match std::mem::replace(&mut self.stage, Stage::Idle) {
            Stage::Idle => None,
            Stage::Copied { bytes, meta } => {
                let status = Arc::new(AtomicU8::new(0));
                let flag = status.clone();
                staging.map_async(wgpu::MapMode::Read, ..bytes, move |r| {
                    flag.store(if r.is_ok() { 1 } else { 2 }, Ordering::Release);
                });
                self.stage = Stage::Mapping { bytes, meta, status };
                None
            }
            Stage::Mapping { bytes, meta, status } => match status.load(Ordering::Acquire) {
                0 => {
                    self.stage = Stage::Mapping { bytes, meta, status };
                    None
                }
                1 => match read_mapped(staging, bytes, |data| read(data, meta)) {
                    Some(result) => {
                        staging.unmap();
                        Some(result)
                    }
                    None => {
                        bevy::log::error!("{}: the staging buffer was released (the device is lost)", self.label);
                        self.staging = None;
                        None
                    }
                },
                _ => {
                    bevy::log::error!("{}: mapping the staging buffer failed; retrying", self.label);
                    None
                }
            },
        }
    }
}

/// Runs `read` on the first `bytes` of a mapped buffer; `None` if the buffer was released
/// meanwhile (a lost device releases every buffer, mapped ones too, at its next poll). wgpu 29
/// has no fallible way to read a mapped range (it panics), so that panic is caught here.
pub fn read_mapped<R>(buffer: &wgpu::Buffer, bytes: u64, read: impl FnOnce(&[u8]) -> R) -> Option<R> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| read(&buffer.get_mapped_range(..bytes)))).ok()
}
