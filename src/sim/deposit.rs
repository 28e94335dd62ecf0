//! Settled snow baked into the terrain: a particle at rest long enough ([`SnowBaking`]) leaves the
//! simulation and its volume joins the [`SnowDeposit`], a height field on the terrain's samples
//! that later snow collides with, that is drawn as part of the terrain, and that a game can read,
//! save and clear ([`ClearDeposit`]).

use std::sync::{Arc, Mutex};

use bevy::math::DVec2;
use bevy::prelude::*;
use serde::{Deserialize, Serialize};

use super::layout::DEPTH_QUANTUM;
use crate::params::InvalidParam;
use crate::terrain::TerrainPlanes;
use crate::terrain::asc::{AscHeader, write_asc};

/// When a particle counts as settled and is baked into the [`SnowDeposit`]. Opt-in: insert it to
/// have settled snow bake (the default values suit game-sized particles). Needs the granular
/// contact law, whose per-particle history keeps the rest time; with the paper's law nothing
/// bakes (a warning says so). Invalid values (not finite and positive) are refused with a
/// warning and nothing bakes until they are fixed.
#[derive(Resource, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Resource)]
#[serde(default)]
pub struct SnowBaking {
    /// A particle slower than this is at rest (m/s).
    pub rest_speed: f32,
    /// Rest without a break after which it bakes (s).
    pub rest_time: f32,
    /// Frames between copies of the deposit from the GPU while it changes (≥ 1), and between
    /// redraws of the terrain under it on either path.
    pub readback_interval: u32,
}

impl Default for SnowBaking {
    fn default() -> Self {
        Self { rest_speed: 0.1, rest_time: 1.0, readback_interval: 10 }
    }
}

impl SnowBaking {
    /// Checks that the speed and time are finite and positive.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        for (field, value) in [("SnowBaking::rest_speed", self.rest_speed), ("SnowBaking::rest_time", self.rest_time)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(InvalidParam { field, value: value.to_string(), range: "finite and > 0".into() });
            }
        }
        Ok(())
    }

    /// Writes the baking part of the simulation uniform: these values when valid, else none
    /// (`bake_time` 0).
    pub fn write_uniform(baking: Option<&Self>, u: &mut super::layout::SimUniform) {
        let valid = baking.filter(|b| b.validate().is_ok());
        u.bake_speed = valid.map_or(0.0, |b| b.rest_speed);
        u.bake_time = valid.map_or(0.0, |b| b.rest_time);
    }
}

/// Empties the [`SnowDeposit`] (on the GPU and the CPU path); [`super::ResetAvalanche`] does too.
#[derive(Message, Clone, Copy, Debug, Default)]
pub struct ClearDeposit;

/// The baked snow: a depth per terrain height sample, in counts of `DEPTH_QUANTUM` m³ over the
/// sample's cell area (`depth = counts·DEPTH_QUANTUM / cell²`), interpolated over the terrain's
/// triangles as the heights are. The collision surface is the terrain plus this depth.
///
/// On the CPU path it is the simulation's own, every frame; on the GPU path a copy read back a
/// few frames after a particle bakes (at most every [`SnowBaking::readback_interval`] frames),
/// never stalling a frame. Its volume is exact: the sum of the baked particles' volumes (mass
/// over `TerrainContact::flow_density`), within one count each.
#[derive(Resource, Clone, Debug, Default)]
pub struct SnowDeposit {
    /// The terrain under it, its heights raised by the deposit: what the snow collides with.
    surface: Option<TerrainPlanes>,
    /// The bare terrain's heights.
    terrain: Arc<Vec<f32>>,
    /// Counts per height sample, `(cells.x + 1) × (cells.y + 1)`, row-major.
    counts: Arc<Vec<u32>>,
    /// Bumped on every change.
    generation: u64,
}

impl SnowDeposit {
    /// An empty deposit on `planes`.
    pub fn on(planes: &TerrainPlanes) -> Self {
        let mut d = Self::default();
        d.fit(planes);
        d
    }

    /// The deposit `counts` (one per height sample of `planes`; `None` if the length differs).
    pub fn from_counts(planes: &TerrainPlanes, counts: Vec<u32>) -> Option<Self> {
        (counts.len() == planes.heights.len()).then(|| {
            let mut d = Self::on(planes);
            let per = deposit_height_per_count(planes.cell_size);
            let heights = planes.heights.iter().zip(&counts).map(|(h, &c)| h + c as f32 * per).collect();
            if let Some(surface) = d.surface.as_mut() {
                surface.heights = Arc::new(heights);
            }
            d.counts = Arc::new(counts);
            d
        })
    }

    /// Whether it lies on `planes` (the same terrain generation).
    pub fn lies_on(&self, planes: &TerrainPlanes) -> bool {
        self.surface.as_ref().is_some_and(|s| s.generation == planes.generation && s.heights.len() == planes.heights.len())
    }

    /// Makes this an empty deposit on `planes` unless it already [lies on](Self::lies_on) them.
    pub fn fit(&mut self, planes: &TerrainPlanes) {
        if self.lies_on(planes) {
            return;
        }
        self.surface = Some(planes.clone());
        self.terrain = planes.heights.clone();
        self.counts = Arc::new(vec![0; planes.heights.len()]);
        self.generation += 1;
    }

    /// Adds `counts` at height sample `sample` (which must exist).
    pub fn add(&mut self, sample: usize, counts: u32) {
        let Some(surface) = self.surface.as_mut() else { return };
        let c = &mut Arc::make_mut(&mut self.counts)[sample];
        *c += counts;
        let h = self.terrain[sample] + *c as f32 * deposit_height_per_count(surface.cell_size);
        Arc::make_mut(&mut surface.heights)[sample] = h;
        if h > surface.height_range.1 {
            surface.height_range.1 = h;
        }
        self.generation += 1;
    }

    /// Empties the deposit (the terrain stays).
    pub fn clear(&mut self) {
        if self.counts.iter().all(|&c| c == 0) {
            return;
        }
        if let Some(surface) = self.surface.as_mut() {
            surface.heights = self.terrain.clone();
        }
        self.counts = Arc::new(vec![0; self.counts.len()]);
        self.generation += 1;
    }

    /// The terrain raised by the deposit (what snow collides with), once on a terrain.
    pub fn surface(&self) -> Option<&TerrainPlanes> {
        self.surface.as_ref()
    }

    /// Counts of `DEPTH_QUANTUM` m³ per height sample, row-major.
    pub fn counts(&self) -> &[u32] {
        &self.counts
    }

    /// Changes with every change of the deposit.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Whether nothing is deposited.
    pub fn is_empty(&self) -> bool {
        self.counts.iter().all(|&c| c == 0)
    }

    /// Volume of the deposit (m³).
    pub fn volume(&self) -> f64 {
        self.counts.iter().map(|&c| c as f64).sum::<f64>() * DEPTH_QUANTUM as f64
    }

    /// Depth (m) at every height sample, row-major (x fastest).
    pub fn depths(&self) -> Vec<f32> {
        let per = self.surface.as_ref().map_or(0.0, |s| deposit_height_per_count(s.cell_size));
        self.counts.iter().map(|&c| c as f32 * per).collect()
    }

    /// Vertical depth (m) of the deposit at world (x, z), interpolated over the triangle there as
    /// the heights are; 0 off the terrain.
    pub fn depth_at(&self, x: f32, z: f32) -> f32 {
        let Some(s) = &self.surface else { return 0.0 };
        match (s.height_at(x, z), bare(s, &self.terrain).height_at(x, z)) {
            (Some(top), Some(ground)) => (top - ground).max(0.0),
            _ => 0.0,
        }
    }

    /// The deposit depths as an ESRI ASCII grid (`.asc`, metres; row 0 at the terrain's smallest
    /// z, which the grid reads as north, as [`crate::terrain::asc`] loads DEMs), with the
    /// terrain's origin as its lower-left easting and −z as northing. `None` before a terrain.
    pub fn to_asc(&self) -> Option<String> {
        let s = self.surface.as_ref()?;
        let rows = s.cells.y + 1;
        let header = AscHeader {
            ncols: s.cells.x + 1,
            nrows: rows,
            lower_left_center: DVec2::new(s.origin.x as f64, -(s.origin.y as f64 + s.cells.y as f64 * s.cell_size as f64)),
            cellsize: s.cell_size as f64,
            nodata: None,
        };
        Some(write_asc(&header, &self.depths()))
    }

    /// Saves [`SnowDeposit::to_asc`] to `path`, atomically ([`crate::atomic::write`]).
    pub fn save_asc(&self, path: &std::path::Path) -> std::io::Result<()> {
        let text = self.to_asc().ok_or_else(|| std::io::Error::other("the deposit lies on no terrain yet"))?;
        crate::atomic::write(path, text)
    }
}

/// The terrain planes of `surface` with the bare heights.
fn bare(surface: &TerrainPlanes, terrain: &Arc<Vec<f32>>) -> TerrainPlanes {
    TerrainPlanes { heights: terrain.clone(), ..surface.clone() }
}

/// Height (m) of one count at a sample of a terrain with cells of `cell_size` m (the WGSL's
/// `deposit_height`, per count).
pub fn deposit_height_per_count(cell_size: f32) -> f32 {
    DEPTH_QUANTUM / (cell_size * cell_size)
}

/// A deposit copied from the GPU: the frame whose bake it follows, and its counts.
pub type DepositCopy = (u32, Vec<u32>);

/// Mailbox for the latest deposit copied from the GPU (shared by both worlds).
#[derive(Resource, Clone, Default)]
pub struct DepositChannel(pub Arc<Mutex<Option<DepositCopy>>>);

/// Warns when baking is asked for but cannot happen: invalid values, or the paper's contact law.
pub(super) fn check_baking(baking: Option<Res<SnowBaking>>, active: Res<crate::params::ActiveParams>, mut warned: Local<bool>) {
    let Some(baking) = baking else { return };
    match baking.validate() {
        Err(err) if baking.is_changed() => warn!("settled snow does not bake: {err}"),
        Ok(()) if active.dem.model == crate::params::ContactModel::Paper && !*warned => {
            warn!("settled snow bakes only with the granular contact law (the paper's keeps no rest time): nothing bakes");
            *warned = true;
        }
        _ => {}
    }
}

/// Keeps [`SnowDeposit`] on the terrain and up to date: from the CPU path's own every
/// [`SnowBaking::readback_interval`] frames while it changes, or from the latest GPU copy taken
/// after the last clear.
pub(super) fn collect_deposit(
    mut deposit: ResMut<SnowDeposit>,
    planes: Option<Res<TerrainPlanes>>,
    cpu: Option<Res<super::CpuBackend>>,
    channel: Res<DepositChannel>,
    spawns: Res<super::FrameSpawns>,
    baking: Option<Res<SnowBaking>>,
    (mut cleared, mut copied): (Local<u32>, Local<u64>),
) {
    let Some(planes) = planes else { return };
    if !deposit.lies_on(&planes) {
        deposit.fit(&planes);
    }
    if spawns.clear_deposit {
        *cleared = spawns.frame;
    }
    let interval = baking.map_or(1, |b| b.readback_interval.max(1));
    match cpu {
        Some(cpu) => {
            let due = spawns.clear_deposit || spawns.frame.is_multiple_of(interval);
            if due && cpu.deposit.lies_on(&planes) && cpu.deposit.generation != *copied {
                *copied = cpu.deposit.generation;
                let generation = deposit.generation + 1;
                *deposit = SnowDeposit { generation, ..cpu.deposit.clone() };
            }
        }
        None => {
            let copy = channel.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take();
            if let Some((frame, counts)) = copy
                && frame >= *cleared
                && let Some(next) = SnowDeposit::from_counts(&planes, counts)
                && next.counts != deposit.counts
            {
                let generation = deposit.generation + 1;
                *deposit = SnowDeposit { generation, ..next };
            }
        }
    }
}

/// Remakes the terrain chunk meshes under the part of the deposit that changed since they were
/// last made, on the terrain raised by the deposit: the baked snow is drawn as smooth terrain.
pub(super) fn redraw_deposit(
    deposit: Res<SnowDeposit>,
    chunks: Query<(&crate::terrain::TerrainChunk, &Mesh3d)>,
    meshes: Option<ResMut<Assets<Mesh>>>,
    mut drawn: Local<(u64, Vec<u32>)>,
) {
    let (Some(mut meshes), Some(surface)) = (meshes, deposit.surface()) else { return };
    if !deposit.is_changed() {
        return;
    }
    let (generation, counts) = &mut *drawn;
    if *generation != surface.generation || counts.len() != deposit.counts.len() {
        // New chunks of a new terrain show it bare.
        *generation = surface.generation;
        *counts = vec![0; deposit.counts.len()];
    }
    let w = (surface.cells.x + 1) as usize;
    let changed = counts.iter().zip(deposit.counts.iter()).enumerate().filter(|(_, (a, b))| a != b).map(|(i, _)| UVec2::new((i % w) as u32, (i / w) as u32));
    let Some((lo, hi)) = changed.fold(None, |r: Option<(UVec2, UVec2)>, s| Some(r.map_or((s, s), |(lo, hi)| (lo.min(s), hi.max(s))))) else { return };
    counts.clone_from(&deposit.counts);
    let map = crate::terrain::Heightmap {
        width: surface.cells.x + 1,
        depth: surface.cells.y + 1,
        cell_size: surface.cell_size,
        origin: surface.origin,
        heights: surface.heights.to_vec(),
    };
    // A sample's normals reach one sample on, and a chunk spans samples lo..=hi of its cells.
    let (lo, hi) = (lo.saturating_sub(UVec2::ONE), hi + UVec2::ONE);
    for (chunk, mesh) in &chunks {
        let (c0, c1) = chunk.cells;
        if c1.x < lo.x || c1.y < lo.y || c0.x > hi.x || c0.y > hi.y {
            continue;
        }
        if let Some(mut m) = meshes.get_mut(&mesh.0) {
            *m = crate::terrain::mesh::chunk_mesh(&map, c0.x, c0.y, c1.x, c1.y, chunk.step, chunk.skirt);
        }
    }
}
