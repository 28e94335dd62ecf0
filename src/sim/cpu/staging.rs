//! What the step's tiles stage (twin of `stage_tile` in stage.wgsl), for the traffic model. A
//! tile is one workgroup of the step: `STEP_TILE` consecutive sorted slots. Before they gather,
//! its threads load the positions of the slots their gathers can visit into workgroup memory,
//! once, and read them there. Each row piece of a gather has a key (its row (dy, dz) and where
//! the row wraps, [`super::for_each_keyed_row_piece`]); per key the tile's pieces span the slots
//! from the least start to the greatest end of its particles' pieces, and those intervals merge
//! into runs where they overlap or touch. Particles sorted by cell make each run hug the tile, so
//! a tile loads six to ten slots a particle instead of the ~25 candidates each particle visits.
//! Where the runs hold more than [`STAGED_SLOTS`] the tile stages its runs shortest first while
//! they fit, and its particles read the pieces of the other runs from storage, as without
//! staging: a tile that straddles two stretches of the slope in one row of the sort grid (a grid
//! wrapped in x or y) gets a few long runs spanning the slots between them, and stages the rest.

use super::{for_each_keyed_row_piece, gather_reach, in_grid};
use crate::compute::constants::{STAGE_KEYS, STAGED_SLOTS};
use crate::sim::grid::SimGrid;
use crate::sim::layout::{Particle, SimUniform};

/// What a tile of sorted particles stages.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TileStaging {
    /// Slots staged (≤ [`STAGED_SLOTS`]).
    pub slots: u32,
    /// Runs left to storage (where the runs overflow).
    pub runs_left: u32,
    /// Bit `key` is set where the pieces of that key are read from the staged copy.
    keys: u128,
}

impl TileStaging {
    /// Whether the tile's pieces of staging key `key` are read from the staged copy.
    pub fn stages(&self, key: usize) -> bool {
        self.keys >> key & 1 != 0
    }
}

const _: () = assert!(STAGE_KEYS <= u128::BITS);

/// What a tile of sorted particles stages under `u`, with the grid's cell table `cell_start`.
pub fn stage_tile(grid: &SimGrid, cell_start: &[u32], tile: &[Particle], u: &SimUniform) -> TileStaging {
    let mut bounds = [(u32::MAX, 0u32); STAGE_KEYS as usize];
    for p in tile.iter().filter(|p| in_grid(p)) {
        for_each_keyed_row_piece(grid, cell_start, p.position(), gather_reach(u, p.radius()), |key, r| {
            if !r.is_empty() {
                bounds[key] = (bounds[key].0.min(r.start as u32), bounds[key].1.max(r.end as u32));
            }
        });
    }
    staged_runs(bounds)
}

/// What a tile stages whose pieces of each staging key span the slots `bounds[key] = (lo, hi)`
/// (none where lo ≥ hi): the runs they merge into, shortest first (ties in slot order) while
/// they fit in [`STAGED_SLOTS`].
pub fn staged_runs(bounds: [(u32, u32); STAGE_KEYS as usize]) -> TileStaging {
    let mut staging = TileStaging::default();
    let mut runs = merged_runs(bounds);
    runs.sort_by_key(|run| run.1 - run.0);
    for (i, &(lo, hi, keys)) in runs.iter().enumerate() {
        if staging.slots + (hi - lo) > STAGED_SLOTS {
            staging.runs_left = (runs.len() - i) as u32;
            break;
        }
        staging.slots += hi - lo;
        staging.keys |= keys;
    }
    staging
}

/// The runs `(first slot, end, keys)` the intervals `bounds[key] = (lo, hi)` merge into where
/// they overlap or touch, in slot order (empty intervals, lo ≥ hi, ignored).
fn merged_runs(bounds: [(u32, u32); STAGE_KEYS as usize]) -> Vec<(u32, u32, u128)> {
    let mut keys: Vec<usize> = (0..bounds.len()).filter(|&k| bounds[k].0 < bounds[k].1).collect();
    keys.sort_by_key(|&k| bounds[k].0);
    let mut runs: Vec<(u32, u32, u128)> = Vec::new();
    for k in keys {
        let (lo, hi) = bounds[k];
        match runs.last_mut() {
            Some(run) if lo <= run.1 => {
                run.1 = run.1.max(hi);
                run.2 |= 1 << k;
            }
            _ => runs.push((lo, hi, 1 << k)),
        }
    }
    runs
}
