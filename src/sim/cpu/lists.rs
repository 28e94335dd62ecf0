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
//! drops the lists. Radii must not change while they are kept. Each list keeps that order from
//! substep to substep and takes it anew only where the list's particle or one of its partners
//! has changed cells (the sort by cell is stable), a few lists in a hundred a substep in a
//! flowing bed; a build finds each pair once, from its lower slot.
//!
//! The lists also halve the contact evaluations, as LAMMPS's half lists with Newton's third law
//! do: each pair is evaluated once, as the particle of the lower id sees it
//! (`NeighbourLists::pair_forces` for the paper's law, `NeighbourLists::granular_pairs` for the
//! granular one, whose history both sides share), and the other takes it mirrored. Both laws are
//! antisymmetric in IEEE arithmetic (every operation on the swapped pair is the same operation
//! on negated operands), up to the sign of zero components, which a sum that starts at +0 never
//! sees and the granular history stores as +0; so each particle, summing in the gather's order,
//! gets the cell gather's forces, torques and history to the bit (and takes a depth-averaged
//! law's flow mean over the same partners, as the gather does).

use bevy::math::{IVec3, Vec3A, Vec4};
use rayon::prelude::*;

use super::{GranularContact, contact_force, granular_force, in_grid, lanes, remembered, rolling_budget, within_reach};
use crate::compute::constants::NEIGHBOUR_REACH;
use crate::sim::grid::{FOLD_SKEW_X, FOLD_SKEW_Z, SimGrid};
use crate::sim::layout::{Particle, ParticleHistory, SimUniform};

/// Partners a list may hold for the list to be used; a particle with more (a pile-up far
/// denser than a packing) is gathered from the cells instead.
pub(super) const LIST_MAX: usize = 48;

/// The skin as a fraction of the grid's cell size: a list holds partners up to this far (m)
/// beyond the law's reach. Smaller lists against more frequent builds: in the benchmark's bed
/// 0.2 (LAMMPS's 0.2 m for its 1 m grains) made the paper's law 7–18 % faster than 0.1 at 16 K
/// and 8 % at 128 K, and 0.3 no faster than 0.2.
pub const SKIN_OF_CELL: f32 = 0.2;

// A list's reach, at most NEIGHBOUR_REACH·(half a cell + half a cell) + the skin, must stay
// under 1.5 cells, so that the cells a build scans span at most four a side.
const _: () = assert!(NEIGHBOUR_REACH + SKIN_OF_CELL < 1.5);

/// The flag of a [`NeighbourLists`] source entry whose force is negated.
const NEGATED: u32 = 1 << 31;

/// Particles per list-building task.
const CHUNK: usize = 2048;

/// An id's [`NeighbourLists`] `ordered` count while its order is to be taken anew.
const UNORDERED: u32 = u32::MAX;

/// An id's `ordered` count where its list is longer than [`LIST_MAX`] (gathered from the cells).
const OVERLONG: u32 = u32::MAX - 1;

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
    /// The partners (ids) of id i are `partners[start[i]..start[i + 1]]`: entry e of the
    /// lists names partner `partners[e]` of id `owners[e]`, and `sources[e]` the pair it
    /// belongs to (an index into `pair_ids`), with [`NEGATED`] set where the owner's id is the
    /// higher (the lists are symmetric: each pair has an entry in both lists).
    start: Vec<u32>,
    partners: Vec<u32>,
    owners: Vec<u32>,
    sources: Vec<u32>,
    /// Each pair once, as (lower id, higher id), in the order of the lower id's entries.
    pair_ids: Vec<[u32; 2]>,
    /// Each id's position at the build (NaN where it was not in the grid).
    anchors: Vec<Vec3A>,
    /// The mean displacement since the build, as of the last check (m).
    drift: Vec3A,
    /// The reach, as a factor of the radii's sum, the lists were built for (0: none built).
    factor: f32,
    /// The skin they were built with (m).
    skin: f32,
    /// Whether each pair's force is evaluated once where it can be (else every particle
    /// evaluates its own); on unless turned off.
    pub pairs: bool,
    /// Substeps that evaluated each pair once so far.
    pub pair_substeps: u64,
    ids_spare: Vec<u32>,
    /// Each id's entries in the cell gather's order, in the id's range of the lists: the gather
    /// visits `order[start[i]..start[i] + ordered[i]]` (`ordered[i]` may also be [`UNORDERED`]
    /// or [`OVERLONG`]). An order stays the gather's while no particle of the id's list or the
    /// id itself changes cells: the sort by cell is stable, so two particles that both keep
    /// their cells keep their order of slots, and the rank of their cells among the 27.
    order: Vec<u32>,
    ordered: Vec<u32>,
    /// Each id's cell when its neighbourhood's order was last checked.
    cells: Vec<u32>,
    /// The grid's dimensions the orders were taken in.
    order_dims: [u32; 3],
    /// Orders taken anew so far (a particle's, after it or one of its partners changed cells).
    pub orders_taken: u64,
}

impl NeighbourLists {
    /// Lists in use, none built yet.
    pub fn new() -> Self {
        Self { enabled: true, pairs: true, ..Self::default() }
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
    /// cells around a particle: a partner two cells away now may be one cell away later. Each
    /// pair is found once, from its lower slot (the distance test is symmetric), and entered
    /// in both lists.
    pub(super) fn build(&mut self, grid: &SimGrid, cell_start: &[u32], sorted: &[Particle], factor: f32) {
        let skin = SKIN_OF_CELL * grid.cell_size;
        // Each particle's partners of higher slots, by runs of slots.
        let chunks: Vec<(Vec<u32>, Vec<u32>)> = sorted
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(c, chunk)| {
                let (mut counts, mut partners) = (Vec::with_capacity(chunk.len()), Vec::with_capacity(chunk.len() * 8));
                for (j, p) in (c * CHUNK..).zip(chunk) {
                    let before = partners.len();
                    if in_grid(p) {
                        let (pa, ra) = (Vec3A::from_vec4(p.pos_radius), p.radius());
                        // Every cell within the farthest reach (the largest radius is at most half
                        // a cell): up to four a side, distinct as the grid is at least four wide.
                        let far = factor * (ra + 0.5 * grid.cell_size) + skin;
                        let (lo, hi) = (grid.cell_coord(p.position() - far), grid.cell_coord(p.position() + far));
                        let mut scan = |range: std::ops::Range<usize>| {
                            let first = range.start.max(j + 1);
                            for (k, b) in (first..).zip(&sorted[first.min(range.end)..range.end]) {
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
        // The pairs, numbered in the order of their lower slots; each slot's count of partners.
        let n = sorted.len();
        let (mut degree, mut upper) = (vec![0u32; n], Vec::with_capacity(n));
        self.pair_ids.clear();
        let mut j = 0u32;
        for (counts, partners) in &chunks {
            let mut partners = partners.iter();
            for &count in counts {
                upper.push(count);
                degree[j as usize] += count;
                for &k in partners.by_ref().take(count as usize) {
                    degree[k as usize] += 1;
                    self.pair_ids.push([j, k]);
                }
                j += 1;
            }
        }
        drop(chunks);
        self.start.clear();
        self.start.push(0);
        let mut total = 0;
        self.start.extend(degree.iter().map(|&d| {
            total += d;
            total
        }));
        // A list holds its partners of lower slots (in order), then those of higher slots.
        let total = total as usize;
        self.partners.clear();
        self.partners.resize(total, 0);
        self.sources.clear();
        self.sources.resize(total, 0);
        let mut lower: Vec<u32> = self.start[..n].to_vec();
        let mut higher: Vec<u32> = (0..n).map(|i| self.start[i + 1] - upper[i]).collect();
        for (pair, &[i, k]) in self.pair_ids.iter().enumerate() {
            let (e, f) = (higher[i as usize] as usize, lower[k as usize] as usize);
            (self.partners[e], self.sources[e]) = (k, pair as u32);
            (self.partners[f], self.sources[f]) = (i, pair as u32 | NEGATED);
            higher[i as usize] += 1;
            lower[k as usize] += 1;
        }
        self.owners.clear();
        for (i, w) in self.start.windows(2).enumerate() {
            self.owners.extend(std::iter::repeat_n(i as u32, (w[1] - w[0]) as usize));
        }
        let n = sorted.len() as u32;
        self.ids.clear();
        self.ids.extend(0..n);
        self.slots.clear();
        self.slots.extend(0..n);
        self.anchors.clear();
        self.anchors.par_extend(sorted.par_iter().map(|p| if in_grid(p) { Vec3A::from_vec4(p.pos_radius) } else { Vec3A::NAN }));
        self.drift = Vec3A::ZERO;
        self.cells.clear();
        self.ordered.clear();
        self.order.clear();
        self.order.resize(self.partners.len(), 0);
        self.factor = factor;
        self.skin = skin;
        self.builds += 1;
    }

    /// Whether [`NeighbourLists::pair_forces`] can stand in for each particle's own evaluations:
    /// a build enters both sides of every pair, so each entry has a source wherever the pairs'
    /// indices leave [`NEGATED`] free.
    pub(super) fn pairs_usable(&self) -> bool {
        self.valid() && self.pairs && self.pair_ids.len() < NEGATED as usize
    }

    /// Evaluates the paper's law once per pair of the lists into `forces` (by pair), as the
    /// pair's lower id feels it from the other (see [`NeighbourLists::pair_force`]). `sorted`
    /// are the particles in slot order.
    pub(super) fn pair_forces(&mut self, u: &SimUniform, sorted: &[Particle], forces: &mut Vec<Vec3A>) {
        forces.resize(self.pair_ids.len(), Vec3A::ZERO);
        let slots = &self.slots;
        let particle = |id: u32| &sorted[slots[id as usize] as usize];
        forces.par_chunks_mut(CHUNK).zip(self.pair_ids.par_chunks(CHUNK)).for_each(|(forces, pairs)| {
            // Four pairs at a time in SIMD lanes, the same bits as one at a time.
            let (mut fours, mut pair_fours) = (forces.chunks_exact_mut(4), pairs.chunks_exact(4));
            for (f, four) in (&mut fours).zip(&mut pair_fours) {
                let [p, q, r, s] = [four[0], four[1], four[2], four[3]];
                let a = [particle(p[0]), particle(q[0]), particle(r[0]), particle(s[0])];
                let b = [particle(p[1]), particle(q[1]), particle(r[1]), particle(s[1])];
                f.copy_from_slice(&lanes::contact_forces(u, a, b));
            }
            for (f, &[i, m]) in fours.into_remainder().iter_mut().zip(pair_fours.remainder()) {
                let a = particle(i);
                *f = contact_force(u, Vec3A::from_vec4(a.pos_radius), Vec3A::from_vec4(a.vel_inv_mass), a.radius(), particle(m));
            }
        });
        self.pair_substeps += 1;
    }

    /// The force of entry `e`'s partner on its owner, from this substep's
    /// [`NeighbourLists::pair_forces`].
    #[inline]
    pub(super) fn pair_force(&self, forces: &[Vec3A], e: u32) -> Vec3A {
        let source = self.sources[e as usize];
        let f = forces[(source & !NEGATED) as usize];
        if source & NEGATED != 0 { -f } else { f }
    }

    /// Evaluates the granular law once per pair of the lists into `contacts` (by pair), as the
    /// pair's lower id sees it, or `None` where they do not touch (see
    /// [`NeighbourLists::granular_contact`]). `sorted` are the particles in slot order with
    /// `spin_rest` their spins (xyz) from the last substep, `history` the last substep's by its
    /// slots, and `values[j]` the slot there of the particle in slot j.
    pub(super) fn granular_pairs(
        &mut self,
        u: &SimUniform,
        (sorted, spin_rest): (&[Particle], &[Vec4]),
        values: &[u32],
        history: &[ParticleHistory],
        contacts: &mut Vec<PairContact>,
    ) {
        contacts.resize(self.pair_ids.len(), PairContact::default());
        let slots = &self.slots;
        contacts.par_chunks_mut(CHUNK).zip(self.pair_ids.par_chunks(CHUNK)).for_each(|(contacts, pairs)| {
            // A lower id's pairs are consecutive, and meet its entries in nearly their last order.
            let (mut owner, mut cursor) = (u32::MAX, 0);
            for (c, &[i, m]) in contacts.iter_mut().zip(pairs) {
                if i != owner {
                    (owner, cursor) = (i, 0);
                }
                let (ka, kb) = (slots[i as usize] as usize, slots[m as usize] as usize);
                let (a, b, before) = (&sorted[ka], &sorted[kb], values[ka]);
                let spin = |k: usize| Vec3A::from_vec4(spin_rest[k]);
                let xi_old = || remembered(history, (before, &mut cursor), values[kb]);
                let (pa, va, ra, rb) = (Vec3A::from_vec4(a.pos_radius), Vec3A::from_vec4(a.vel_inv_mass), a.radius(), b.radius());
                let contact = granular_force(u, pa, va, spin(ka), ra, a.vel_inv_mass.w, b, spin(kb), xi_old);
                let near = within_reach(pa, ra, Vec3A::from_vec4(b.pos_radius), rb);
                *c = PairContact::new(near, contact.map(|c| (c, rolling_budget(u, c.normal, ra, rb))));
            }
        });
        self.pair_substeps += 1;
    }

    /// Entry `e`'s pair from this substep's [`NeighbourLists::granular_pairs`]: whether its two
    /// lie within [`NEIGHBOUR_REACH`], and where they touch the contact of the entry's owner with
    /// its partner, with its [`rolling_budget`]: the pair's, mirrored where the owner's id is the
    /// higher ([`GranularContact::mirrored`], which equals the owner's own evaluation; the
    /// budget and the reach are the same from either side).
    #[inline]
    pub(super) fn granular_contact(&self, contacts: &[PairContact], e: u32) -> (bool, Option<(GranularContact, f32)>) {
        let source = self.sources[e as usize];
        let pair = &contacts[(source & !NEGATED) as usize];
        let contact = pair.get().map(|(c, budget)| (if source & NEGATED != 0 { c.mirrored() } else { c }, budget));
        (pair.near, contact)
    }

    /// Brings each particle's order of partners up to date with the sort (`keys` are the slots'
    /// cell ids in `grid`): the particles that changed cells since the last check make their own
    /// and their partners' orders stale, and those are taken anew (in the dense bed a few in a
    /// hundred a substep). Call after every reorder and build, before the gathers.
    pub(super) fn refresh_order(&mut self, grid: &SimGrid, keys: &[u32]) {
        if !self.valid() || keys.len() != self.ids.len() {
            return;
        }
        let cells = CellOrder::new(grid);
        let n = self.ids.len();
        if self.cells.len() != n || self.order_dims != cells.dims {
            self.cells.resize(n, 0);
            for (&id, &key) in self.ids.iter().zip(keys) {
                self.cells[id as usize] = key;
            }
            self.ordered.clear();
            self.ordered.resize(n, UNORDERED);
            self.order_dims = cells.dims;
        } else {
            let movers: Vec<u32> = self.ids.par_iter().zip(keys.par_iter()).filter(|&(&id, &key)| self.cells[id as usize] != key).map(|(&id, _)| id).collect();
            for id in movers {
                let id = id as usize;
                self.cells[id] = keys[self.slots[id] as usize];
                self.ordered[id] = UNORDERED;
                // The lists are symmetric: these are all the lists that name the mover.
                for &m in &self.partners[self.start[id] as usize..self.start[id + 1] as usize] {
                    self.ordered[m as usize] = UNORDERED;
                }
            }
        }
        // Each task takes the stale orders of a run of ids, in that run's part of `order`.
        let (mut order, mut ordered) = (std::mem::take(&mut self.order), std::mem::take(&mut self.ordered));
        let mut pieces = Vec::with_capacity(n.div_ceil(CHUNK));
        let (mut order_rest, mut ordered_rest) = (&mut order[..], &mut ordered[..]);
        for first in (0..n).step_by(CHUNK) {
            let last = (first + CHUNK).min(n);
            let (o, tail) = std::mem::take(&mut order_rest).split_at_mut((self.start[last] - self.start[first]) as usize);
            order_rest = tail;
            let (c, tail) = std::mem::take(&mut ordered_rest).split_at_mut(last - first);
            ordered_rest = tail;
            pieces.push((first, o, c));
        }
        let this = &*self;
        let taken: u64 = pieces
            .into_par_iter()
            .map(|(first, order, counts)| {
                let base = this.start[first];
                let mut taken = 0;
                for (id, count) in (first..).zip(counts.iter_mut()).filter(|(_, c)| **c == UNORDERED) {
                    let range = (this.start[id] - base) as usize..(this.start[id + 1] - base) as usize;
                    *count = this.take_order(&cells, keys, id, &mut order[range]);
                    taken += 1;
                }
                taken
            })
            .sum();
        (self.order, self.ordered) = (order, ordered);
        self.orders_taken += taken;
    }

    /// The entries of id `id`'s list in the cell gather's order into `out` (its range of
    /// `order`), returning how many the gather visits, or [`OVERLONG`] if its list is longer
    /// than [`LIST_MAX`]. Partners beyond the 27 cells are looked for only where the law
    /// reaches past touching: a touching partner is within one cell (the grid's invariant), so
    /// it is always among them. The order is by slot where none of the 27 cells wraps around
    /// the grid, else by the cell's place among the 27, then by slot.
    fn take_order(&self, cells: &CellOrder, keys: &[u32], id: usize, out: &mut [u32]) -> u32 {
        if out.len() > LIST_MAX {
            return OVERLONG;
        }
        let beyond_cell = self.factor > 1.0;
        let home = cells.coords(keys[self.slots[id] as usize]);
        let interior = cells.interior(home);
        let mut sort_keys = [0u64; LIST_MAX];
        let mut len = 0;
        for e in self.start[id]..self.start[id + 1] {
            let k = self.slots[self.partners[e as usize] as usize];
            let key = if interior && !beyond_cell {
                k as u64
            } else {
                let Some(rank) = cells.rank(home, keys[k as usize]) else { continue };
                // Away from the grid's wrap the gather's order is the slots' order.
                if interior { k as u64 } else { (rank as u64) << 32 | k as u64 }
            };
            // Insertion: the lists are built in slot order, so this is nearly always an append.
            let mut i = len;
            while i > 0 && sort_keys[i - 1] > key {
                sort_keys[i] = sort_keys[i - 1];
                out[i] = out[i - 1];
                i -= 1;
            }
            sort_keys[i] = key;
            out[i] = e;
            len += 1;
        }
        len as u32
    }

    /// The entries of the list of the particle in slot `j` in the cell gather's order, as of the
    /// last [`NeighbourLists::refresh_order`]; `None` if its list is longer than [`LIST_MAX`]
    /// (gather it from the cells).
    #[inline]
    pub(super) fn entries_in_order(&self, j: usize) -> Option<&[u32]> {
        let id = self.ids[j] as usize;
        let count = self.ordered[id];
        debug_assert_ne!(count, UNORDERED, "the lists' order is refreshed before the gathers");
        if count >= OVERLONG {
            return None;
        }
        let first = self.start[id] as usize;
        Some(&self.order[first..first + count as usize])
    }

    /// The slot of entry `e`'s partner.
    #[inline]
    pub(super) fn partner_slot(&self, e: u32) -> usize {
        self.slots[self.partners[e as usize] as usize] as usize
    }
}

/// A pair's granular contact as [`NeighbourLists::granular_pairs`] keeps it: a
/// [`GranularContact`] with its [`rolling_budget`] in 48 bytes instead of 64 (the gathers read
/// each once, from memory), a negative `normal` where the two do not touch (a touching
/// contact's F_n is at least 0), and whether they lie within [`NEIGHBOUR_REACH`], so that the
/// gathers need not read the partner's position.
#[derive(Clone, Copy, Debug)]
pub(super) struct PairContact {
    force: [f32; 3],
    twist: [f32; 3],
    xi: [f32; 3],
    normal: f32,
    budget: f32,
    near: bool,
}

impl Default for PairContact {
    fn default() -> Self {
        Self::new(false, None)
    }
}

impl PairContact {
    #[inline]
    fn new(near: bool, c: Option<(GranularContact, f32)>) -> Self {
        match c {
            Some((c, budget)) => Self { force: c.force.to_array(), twist: c.twist.to_array(), xi: c.xi.to_array(), normal: c.normal, budget, near },
            None => Self { force: [0.0; 3], twist: [0.0; 3], xi: [0.0; 3], normal: -1.0, budget: 0.0, near },
        }
    }

    #[inline]
    fn get(&self) -> Option<(GranularContact, f32)> {
        (self.normal >= 0.0).then(|| {
            let c = GranularContact {
                force: Vec3A::from_array(self.force),
                twist: Vec3A::from_array(self.twist),
                xi: Vec3A::from_array(self.xi),
                normal: self.normal,
            };
            (c, self.budget)
        })
    }
}

/// The larger of two deviations, NaN if either is (a position that is no longer finite).
fn nan_max(a: f32, b: f32) -> f32 {
    if a.is_nan() || b.is_nan() { f32::NAN } else { a.max(b) }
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
        // A neighbour across the x or z wrap lies in the next fold, its skew further in y.
        let mut skew = 0u32;
        for (a, fold_skew) in [(0, FOLD_SKEW_X), (2, FOLD_SKEW_Z)] {
            // The wrapped difference plus one: 0, 1 or 2 for a neighbour (dims ≥ 4).
            d[a] = o[a].wrapping_sub(home[a]).wrapping_add(1) & (self.dims[a] - 1);
            if d[a] > 2 {
                return None;
            }
            if home[a] == 0 && d[a] == 0 {
                skew = skew.wrapping_sub(fold_skew as u32);
            } else if home[a] + 1 == self.dims[a] && d[a] == 2 {
                skew = skew.wrapping_add(fold_skew as u32);
            }
        }
        d[1] = o[1].wrapping_sub(home[1]).wrapping_sub(skew).wrapping_add(1) & (self.dims[1] - 1);
        if d[1] > 2 {
            return None;
        }
        let row = d[2] * 3 + d[1];
        let contiguous = home[0] >= 1 && home[0] + 1 < self.dims[0];
        Some(if contiguous { row * 3 } else { row * 3 + d[0] })
    }
}
