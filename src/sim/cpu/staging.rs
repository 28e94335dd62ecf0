//! What the step's tiles stage (twin of `stage_tile` in stage.wgsl), for the traffic model. A
//! tile is one workgroup of the step: `STEP_TILE` consecutive sorted slots. Before they gather,
//! its threads load the positions of every slot their gathers can visit into workgroup memory,
//! once, and read them there. Each row piece of a gather has a key (its row (dy, dz) and where
//! the row wraps, [`super::for_each_keyed_row_piece`]); the tile stages, per key, the slots from
//! the least start to the greatest end of its particles' pieces, those intervals merged where
//! they overlap. Particles sorted by cell make each interval hug the tile, so a tile loads six to
//! ten slots a particle instead of the ~25 candidates each particle visits. Where the merged
//! intervals hold more than [`STAGED_SLOTS`], the tile's particles read their candidates from
//! storage, as without staging.

use super::{for_each_keyed_row_piece, gather_reach, in_grid};
use crate::compute::constants::{STAGE_KEYS, STAGED_SLOTS};
use crate::sim::grid::SimGrid;
use crate::sim::layout::{Particle, SimUniform};

/// The slots a tile of sorted particles stages (0 where it reads its candidates from storage),
/// under `u`, with the grid's cell table `cell_start`.
pub fn staged_slots(grid: &SimGrid, cell_start: &[u32], tile: &[Particle], u: &SimUniform) -> u32 {
    let mut bounds = [(u32::MAX, 0u32); STAGE_KEYS as usize];
    for p in tile.iter().filter(|p| in_grid(p)) {
        for_each_keyed_row_piece(grid, cell_start, p.position(), gather_reach(u, p.radius()), |key, r| {
            if !r.is_empty() {
                bounds[key] = (bounds[key].0.min(r.start as u32), bounds[key].1.max(r.end as u32));
            }
        });
    }
    let total = merged_len(bounds);
    if total <= STAGED_SLOTS { total } else { 0 }
}

/// How many slots the union of the intervals `lo..hi` holds (empty ones, lo ≥ hi, ignored).
fn merged_len(mut intervals: [(u32, u32); STAGE_KEYS as usize]) -> u32 {
    intervals.sort_unstable();
    let (mut total, mut end) = (0, 0);
    for (lo, hi) in intervals.into_iter().filter(|(lo, hi)| lo < hi) {
        total += hi.saturating_sub(lo.max(end));
        end = end.max(hi);
    }
    total
}
