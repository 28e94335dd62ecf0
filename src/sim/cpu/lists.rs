//! Verlet neighbour lists for the CPU path's gathers: each particle's partners within its reach
//! plus a skin, kept for as long as no particle has moved half the skin relative to the others,
//! so a substep visits about its touching neighbours instead of every particle of the 27
//! surrounding cells (in a dense bed 12 instead of 31), as LAMMPS does. The GPU path keeps the
//! cells: there the gather's loads are coalesced and a list would cost its own memory.
//!
//! The lists change the loop, not the result. A substep visits a particle's partners in the
//! order the cell gather would visit them (ascending slot where none of the 27 cells wraps
//! around the grid, else by the cell's place among the 27, then by slot), and a partner outside
//! its list is beyond the reach of anything the gather lets act, so forces, contact history and
//! flow means equal the cell gather's to the bit. A list never names a removed particle: every
//! removal (off the terrain, non-finite, baked) and every added, dropped or restored particle
//! drops the lists. Radii must not change while they are kept.

use bevy::math::{IVec3, Vec3A};
use rayon::prelude::*;

use super::in_grid;
use crate::sim::grid::SimGrid;
use crate::sim::layout::Particle;

/// Partners a list may hold for the list to be used; a particle with more (a pile-up far
/// denser than a packing) is gathered from the cells instead.
pub(super) const LIST_MAX: usize = 48;

/// The skin as a fraction of the grid's cell size: a list holds partners up to this far (m)
/// beyond the law's reach. Smaller lists against more frequent builds.
pub const SKIN_OF_CELL: f32 = 0.1;

/// Particles per list-building task.
const CHUNK: usize = 2048;

/// The lists, kept by identity: a particle's id is its slot at the last build, and it follows
/// the particle through every reorder since.
#[derive(Clone, Debug, Default)]
pub struct NeighbourLists {
    /// Whether the CPU path keeps lists at all (else every substep gathers from the cells).
    pub enabled: bool,
    /// Builds so far.
    pub builds: u64,
    /// The id of the particle in each slot.
    ids: Vec<u32>,
    /// The slot of each id.
    slots: Vec<u32>,
    /// The partners (ids) of id i are `partners[start[i]..start[i + 1]]`.
    start: Vec<u32>,
    partners: Vec<u32>,
    /// Each id's position at the build (NaN where it was not in the grid).
    anchors: Vec<Vec3A>,
    /// The mean displacement since the build, as of the last check (m).
    drift: Vec3A,
    /// The reach, as a factor of the radii's sum, the lists were built for (0: none built).
    factor: f32,
    /// The skin they were built with (m).
    skin: f32,
    ids_spare: Vec<u32>,
}

impl NeighbourLists {
    /// Lists in use, none built yet.
    pub fn new() -> Self {
        Self { enabled: true, ..Self::default() }
    }

    /// Drops the lists (the next substep builds them anew).
    pub fn invalidate(&mut self) {
        self.factor = 0.0;
    }

    /// Whether lists are built and in use.
    pub fn valid(&self) -> bool {
        self.enabled && self.factor > 0.0
    }

    /// Follows a reorder: the particle now in slot j was in slot `values[j]`.
    pub(super) fn follow(&mut self, values: &[u32]) {
        if !self.valid() || values.len() != self.ids.len() {
            self.invalidate();
            return;
        }
        let mut ids = std::mem::take(&mut self.ids_spare);
        ids.clear();
        ids.par_extend(values.par_iter().map(|&i| self.ids[i as usize]));
        for (slot, &id) in ids.iter().enumerate() {
            self.slots[id as usize] = slot as u32;
        }
        self.ids_spare = std::mem::replace(&mut self.ids, ids);
    }

    /// Whether the lists still hold every pair of `sorted` (the particles in slot order) within
    /// `factor`·(r_a + r_b): built for that factor, and no particle in the grid has moved more
    /// than half the skin from where it was at the build relative to a common displacement D
    /// (then two particles have closed in by less than |d_a − D| + |d_b − D| < skin, whatever
    /// D is). D is the mean displacement of the last check, so a flow moving as one keeps its
    /// lists; one pass over the particles.
    pub(super) fn hold(&mut self, sorted: &[Particle], factor: f32) -> bool {
        if !self.valid() || self.factor != factor || sorted.len() != self.ids.len() {
            return false;
        }
        let reference = self.drift;
        let (sum, count, deviation, extent) = sorted
            .par_iter()
            .zip(self.ids.par_iter())
            .filter(|(p, _)| in_grid(p))
            .map(|(p, &id)| {
                let d = Vec3A::from_vec4(p.pos_radius) - self.anchors[id as usize];
                (d, 1u32, (d - reference).length(), p.position().abs().max_element())
            })
            .reduce(|| (Vec3A::ZERO, 0, 0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1, nan_max(a.2, b.2), a.3.max(b.3)));
        if count > 0 {
            self.drift = sum / count as f32;
        }
        // Rounding of positions at the largest coordinate must not eat into the margin.
        deviation < 0.5 * self.skin - 8.0 * f32::EPSILON * extent
    }

    /// Builds the lists of `sorted` from the cells: every particle in the grid within
    /// `factor`·(r_a + r_b) + skin, the particle itself excepted. That reaches past the 27
    /// cells around a particle: a partner two cells away now may be one cell away later.
    pub(super) fn build(&mut self, grid: &SimGrid, cell_start: &[u32], sorted: &[Particle], factor: f32) {
        let skin = SKIN_OF_CELL * grid.cell_size;
        let chunks: Vec<(Vec<u32>, Vec<u32>)> = sorted
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(c, chunk)| {
                let (mut counts, mut partners) = (Vec::with_capacity(chunk.len()), Vec::with_capacity(chunk.len() * 16));
                for (j, p) in (c * CHUNK..).zip(chunk) {
                    let before = partners.len();
                    if in_grid(p) {
                        let (pa, ra) = (Vec3A::from_vec4(p.pos_radius), p.radius());
                        // Every cell within the farthest reach (the largest radius is at most half
                        // a cell): up to four a side, distinct as the grid is at least four wide.
                        let far = factor * (ra + 0.5 * grid.cell_size) + skin;
                        let (lo, hi) = (grid.cell_coord(p.position() - far), grid.cell_coord(p.position() + far));
                        let mut scan = |range: std::ops::Range<usize>| {
                            for k in range.filter(|&k| k != j) {
                                let b = &sorted[k];
                                let reach = factor * (ra + b.radius()) + skin;
                                if (pa - Vec3A::from_vec4(b.pos_radius)).length_squared() < reach * reach {
                                    partners.push(k as u32);
                                }
                            }
                        };
                        for z in lo.z..=hi.z {
                            for y in lo.y..=hi.y {
                                // A row of cells whose ids are consecutive (it does not wrap) is
                                // one range of slots.
                                let (first, last) = (grid.cell_id(IVec3::new(lo.x, y, z)), grid.cell_id(IVec3::new(hi.x, y, z)));
                                if last >= first && last - first == (hi.x - lo.x) as u32 {
                                    scan(cell_start[first as usize] as usize..cell_start[last as usize + 1] as usize);
                                } else {
                                    (lo.x..=hi.x).for_each(|x| scan(super::cell_range(cell_start, grid.cell_id(IVec3::new(x, y, z)))));
                                }
                            }
                        }
                    }
                    counts.push((partners.len() - before) as u32);
                }
                (counts, partners)
            })
            .collect();
        self.start.clear();
        self.start.push(0);
        self.partners.clear();
        let mut total = 0;
        for (counts, partners) in &chunks {
            self.start.extend(counts.iter().map(|&n| {
                total += n;
                total
            }));
            self.partners.extend_from_slice(partners);
        }
        let n = sorted.len() as u32;
        self.ids.clear();
        self.ids.extend(0..n);
        self.slots.clear();
        self.slots.extend(0..n);
        self.anchors.clear();
        self.anchors.par_extend(sorted.par_iter().map(|p| if in_grid(p) { Vec3A::from_vec4(p.pos_radius) } else { Vec3A::NAN }));
        self.drift = Vec3A::ZERO;
        self.factor = factor;
        self.skin = skin;
        self.builds += 1;
    }

    /// The partners of the particle in slot `j` in the cell gather's order, as slots, into
    /// `out`; `false` if its list is longer than [`LIST_MAX`] (gather it from the cells).
    /// `keys` are the slots' cell ids. Partners beyond the 27 cells are looked for only where
    /// the law reaches past touching: a touching partner is within one cell (the grid's
    /// invariant), so it is always among them.
    #[inline]
    pub(super) fn partners_in_order(&self, cells: &CellOrder, keys: &[u32], j: usize, out: &mut PartnerBuf) -> bool {
        let beyond_cell = self.factor > 1.0;
        let id = self.ids[j] as usize;
        let list = &self.partners[self.start[id] as usize..self.start[id + 1] as usize];
        if list.len() > LIST_MAX {
            return false;
        }
        out.len = 0;
        let home = cells.coords(keys[j]);
        let interior = cells.interior(home);
        for &m in list {
            let k = self.slots[m as usize];
            let key = if interior && !beyond_cell {
                k as u64
            } else {
                let Some(rank) = cells.rank(home, keys[k as usize]) else { continue };
                // Away from the grid's wrap the gather's order is the slots' order.
                if interior { k as u64 } else { (rank as u64) << 32 | k as u64 }
            };
            // Insertion: the order changes only where a partner has changed cells, so this is
            // nearly always an append.
            let mut i = out.len;
            while i > 0 && out.keys[i - 1] > key {
                out.keys[i] = out.keys[i - 1];
                i -= 1;
            }
            out.keys[i] = key;
            out.len += 1;
        }
        true
    }
}

/// The larger of two deviations, NaN if either is (a position that is no longer finite).
fn nan_max(a: f32, b: f32) -> f32 {
    if a.is_nan() || b.is_nan() { f32::NAN } else { a.max(b) }
}

/// A particle's partners, in the gather's order: one buffer per task, reused particle by
/// particle.
pub(super) struct PartnerBuf {
    keys: [u64; LIST_MAX],
    len: usize,
}

impl PartnerBuf {
    pub(super) fn new() -> Self {
        Self { keys: [0; LIST_MAX], len: 0 }
    }

    /// The partners' slots, in order.
    #[inline]
    pub(super) fn slots(&self) -> impl Iterator<Item = usize> + '_ {
        self.keys[..self.len].iter().map(|&k| k as u32 as usize)
    }
}

/// Where a cell falls in the cell gather's visit of the 27 cells around another.
pub(super) struct CellOrder {
    dims: [u32; 3],
    shift_y: u32,
    shift_z: u32,
}

impl CellOrder {
    pub(super) fn new(grid: &SimGrid) -> Self {
        let d = grid.dims;
        Self { dims: [d.x, d.y, d.z], shift_y: d.x.trailing_zeros(), shift_z: d.x.trailing_zeros() + d.y.trailing_zeros() }
    }

    /// The wrapped coordinates of a cell id (dims are powers of two).
    #[inline]
    pub(super) fn coords(&self, id: u32) -> [u32; 3] {
        [id & (self.dims[0] - 1), (id >> self.shift_y) & (self.dims[1] - 1), id >> self.shift_z]
    }

    /// Whether none of the 27 cells around `home` wraps around the grid: their ids then ascend
    /// in the gather's order.
    #[inline]
    pub(super) fn interior(&self, home: [u32; 3]) -> bool {
        (0..3).all(|a| home[a] >= 1 && home[a] + 1 < self.dims[a])
    }

    /// The rank of cell `other` in the gather's visit around `home`, or `None` if it is not
    /// among the 27: rows (z, then y) in order; within a row one range when its ids are
    /// consecutive (the slots then come in order), else cell by cell (twin of
    /// `for_each_row_piece`).
    #[inline]
    pub(super) fn rank(&self, home: [u32; 3], other: u32) -> Option<u32> {
        let o = self.coords(other);
        let mut d = [0u32; 3];
        for a in 0..3 {
            // The wrapped difference plus one: 0, 1 or 2 for a neighbour (dims ≥ 4).
            d[a] = o[a].wrapping_sub(home[a]).wrapping_add(1) & (self.dims[a] - 1);
            if d[a] > 2 {
                return None;
            }
        }
        let row = d[2] * 3 + d[1];
        let contiguous = home[0] >= 1 && home[0] + 1 < self.dims[0];
        Some(if contiguous { row * 3 } else { row * 3 + d[0] })
    }
}
