//! The bytes a GPU substep moves, pass by pass: every storage load and store its kernels issue
//! (logical traffic, before any cache), counted from what each kernel reads and writes per
//! particle, per neighbour candidate of the 27-cell gather and per entry of the cell table.
//! A test holds each pass's list of storage buffers equal to the ones its WGSL entry points
//! touch (from naga's analysis), so no buffer goes uncounted. On a real GPU most of the gather's
//! candidate reads hit caches; the logical count is what the passes ask of the memory system and
//! what shrinking the layout or the gather cuts. The figures are a substep's after the first of a
//! run of substeps: the first after particles are written, blasted or baked hashes them instead of
//! counting the keys the last step wrote (not counted).

use super::super::layout::{CONTACT_SLOTS, Particle};

/// What one substep's traffic depends on.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Workload {
    /// Particle slots stepped.
    pub particles: u64,
    /// Neighbour candidates the 27-cell gathers visit, summed over particles (the particle
    /// itself excepted, as the kernels skip it), in tiles that do not stage them.
    pub candidates: u64,
    /// Whether the step stages its tiles' candidates (`Kernels::stages`).
    pub staging: bool,
    /// The slots the step's tiles stage in workgroup memory, summed over tiles (their
    /// candidates read them there); 0 without staging.
    pub staged_slots: u64,
    /// The candidates that touch (each contact counted from both sides).
    pub contacts: u64,
    /// The other candidates within the neighbourhood's reach (each pair counted from both sides).
    pub near: u64,
    /// Cell table entries the gathers read (two per row piece).
    pub cell_lookups: u64,
    /// Of those, the entries of particles whose rows are not contiguous, which a staging step
    /// reads twice (for the staging and for the gather); it holds the others' from the staging.
    pub wrapped_lookups: u64,
    /// With the granular law, the partner ids the contacts' searches of the last history read.
    pub history_ids: u64,
    /// With the granular law, the contacts whose ξ those searches found.
    pub history_found: u64,
    /// With the granular law, the entries the new history fills.
    pub history_kept: u64,
    /// Σ over live particles of the live particles in its cell (itself included): what the stable
    /// ordering reads.
    pub cell_mates: u64,
    /// Entries of the cell table (cells, a removed count per tile, the total).
    pub table_entries: u64,
    /// The granular law (contact history) rather than the paper's.
    pub granular: bool,
    /// A depth-averaged terrain law (the flow depth field is built and read, and the gathers read
    /// the neighbourhood's velocities).
    pub depth_averaged: bool,
    /// The granular law reads its neighbours' rest clocks (while baking, or beside a
    /// depth-averaged law; see `reads_neighbourhood`).
    pub neighbour_clocks: bool,
    /// Live particles over the bodies' broad-phase columns (none without bodies).
    pub body_columns: u64,
}

impl Workload {
    /// The workload of the next substep of `cpu` (which builds its grid to count it) under `u`,
    /// with the step `staging` or not: the GPU path holding the same particles does the same
    /// work.
    pub fn of(cpu: &mut crate::sim::cpu::CpuSim, u: &crate::sim::layout::SimUniform, staging: bool) -> Self {
        cpu.build_grid();
        let gather = cpu.gather_counts(u);
        let n = cpu.particles.len() as u32;
        Self {
            particles: n as u64,
            candidates: gather.candidates - if staging { gather.staged_candidates } else { 0 },
            staging,
            staged_slots: if staging { gather.staged_slots } else { 0 },
            contacts: gather.contacts,
            near: gather.near,
            cell_lookups: gather.lookups,
            wrapped_lookups: gather.wrapped_lookups,
            history_ids: gather.history_ids,
            history_found: gather.history_found,
            history_kept: gather.history_kept,
            cell_mates: cpu.cell_mates(),
            table_entries: super::cell_table_len(&cpu.grid, n) as u64,
            granular: u.contact_model == crate::sim::layout::CONTACT_GRANULAR,
            depth_averaged: crate::sim::cpu::depth_averaged(u),
            neighbour_clocks: u.contact_model == crate::sim::layout::CONTACT_GRANULAR && crate::sim::cpu::reads_neighbourhood(u),
            body_columns: cpu.particles.iter().filter(|p| p.is_alive() && cpu.bodies.covers(p.position())).count() as u64,
        }
    }
}

/// What each unit of work costs one buffer, in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Per {
    /// Each particle slot.
    Particle,
    /// Each neighbour candidate of the gather, in a tile that does not stage them.
    Candidate,
    /// Each slot a tile of the step stages.
    StagedSlot,
    /// Each candidate that touches.
    Contact,
    /// Each cell table entry a gather reads.
    CellLookup,
    /// Each partner id a contact's search of the last history reads.
    HistoryId,
    /// Each contact whose ξ that search finds.
    HistoryFound,
    /// Each entry the new history fills.
    KeptEntry,
    /// Each cell table entry a gather of a particle whose rows are not contiguous reads, where
    /// the step stages (the staging read it too; the other particles' rows are held from it).
    StagingLookup,
    /// Each particle of a live particle's cell, summed over live particles.
    CellMate,
    /// Each entry of the cell table.
    TableEntry,
    /// Each of the 9 flow-depth cells around a particle (depth-averaged laws only).
    DepthCell,
    /// Each particle, with a depth-averaged law only.
    DepthParticle,
    /// Each particle, without a depth-averaged law (the sort counts the keys the step wrote).
    KeptKey,
    /// Each particle over the bodies' broad-phase columns.
    BodyColumn,
    /// Each candidate within the neighbourhood's reach, with a depth-averaged law only.
    FlowNeighbour,
    /// Each candidate within the neighbourhood's reach, where the granular law reads the
    /// neighbours' rest clocks.
    NeighbourClock,
    /// Each candidate within the neighbourhood's reach that does not touch, where the granular
    /// law reads the neighbours' rest clocks.
    ClockOnly,
}

/// One buffer's loads or stores in a pass.
#[derive(Clone, Copy, Debug)]
pub struct Access {
    /// The buffer's name in the pass's WGSL.
    pub buffer: &'static str,
    /// Bytes read per unit.
    pub read: u64,
    /// Bytes written per unit.
    pub written: u64,
    /// The unit.
    pub per: Per,
    /// Only with the granular law.
    pub granular_only: bool,
}

const fn access(buffer: &'static str, read: u64, written: u64, per: Per) -> Access {
    Access { buffer, read, written, per, granular_only: false }
}

const fn granular(buffer: &'static str, read: u64, written: u64, per: Per) -> Access {
    Access { buffer, read, written, per, granular_only: true }
}

const P: u64 = size_of::<Particle>() as u64;
/// A spin (three f32s).
const SPIN: u64 = 12;
const U32: u64 = 4;

/// One pass of the substep: its entry points and the buffers it touches.
pub struct Pass {
    /// Name, as the benchmark prints it.
    pub name: &'static str,
    /// The WGSL entry points it runs, each once per substep.
    pub entry_points: &'static [&'static str],
    /// Its storage accesses.
    pub accesses: &'static [Access],
}

/// The substep's passes, in order.
pub const PASSES: [Pass; 4] = [
    Pass {
        name: "hash",
        entry_points: &["clear_cells", "hash", "count_keys"],
        accesses: &[
            // The keys the step wrote are counted; a depth-averaged law hashes the particles
            // instead, as it clears the flow depth around each.
            access("cell_keys", U32, 0, Per::KeptKey),
            access("particles", P, 0, Per::DepthParticle),
            access("cell_keys", 0, U32, Per::DepthParticle),
            access("ranks", 0, U32, Per::Particle),
            // Cleared, then one atomic add (read and write) per particle.
            access("cell_counts", 0, U32, Per::TableEntry),
            access("cell_counts", U32, U32, Per::Particle),
            access("depth", 0, U32, Per::DepthCell),
        ],
    },
    Pass {
        name: "scan",
        entry_points: &["reduce_blocks", "scan_blocks"],
        accesses: &[
            // Each element read for its block's total, then read and written by the block's scan;
            // the block sums are a 2,048th of that.
            access("data", 2 * U32, U32, Per::TableEntry),
            access("block_sums", 0, 0, Per::TableEntry),
        ],
    },
    Pass {
        name: "cells",
        entry_points: &["scatter", "order_cells"],
        accesses: &[
            // scatter: key, rank and the cell's start, then the slot into the cell's range.
            access("cell_keys", 2 * U32, 0, Per::Particle),
            access("ranks", U32, 0, Per::Particle),
            access("cell_start", 3 * U32, 0, Per::Particle),
            access("unordered", 0, U32, Per::Particle),
            // order_cells: the cell's range (above), each of its particles (the stable rank), then
            // the reorder: the canonical particle to its sorted slot.
            access("unordered", U32, 0, Per::CellMate),
            access("particles", P, 0, Per::Particle),
            access("sorted", 0, P, Per::Particle),
            access("values", 0, U32, Per::Particle),
            // One atomic add of the particle's volume (read and write) into its cell.
            access("depth", U32, U32, Per::DepthParticle),
        ],
    },
    Pass {
        name: "step",
        entry_points: &["step"],
        accesses: &[
            // The row pieces' ends, read by the staging where the step stages and held for the
            // gather (a particle's 9 rows), or read again where the rows split into cells.
            access("cell_start", U32, 0, Per::CellLookup),
            access("cell_start", U32, 0, Per::StagingLookup),
            // Each candidate's position (the particle itself skipped), once a tile where the
            // tile stages them; a touching one's velocity, and with the granular law its id
            // (once) and spin.
            access("sorted", P / 2, 0, Per::Candidate),
            access("sorted", P / 2, 0, Per::StagedSlot),
            access("sorted", P / 2, 0, Per::Contact),
            granular("sorted_values", U32, 0, Per::Contact),
            granular("history_in", SPIN, 0, Per::Contact),
            // Each contact's ξ, searched for in its owner's last entries (the particle's own from
            // where its last search stopped, the partner's from the front, either until an empty
            // one): every partner id read, then the ξ found.
            granular("history_in", U32, 0, Per::HistoryId),
            granular("history_in", 3 * U32, 0, Per::HistoryFound),
            // A depth-averaged law's column velocity: the velocity of each neighbour within reach
            // (the particle's own is at hand); the granular law's rest clocks of those neighbours
            // while baking (and the ids of those that do not touch).
            access("sorted", P / 2, 0, Per::FlowNeighbour),
            granular("sorted_values", U32, 0, Per::ClockOnly),
            granular("history_in", U32, 0, Per::NeighbourClock),
            // The particle itself for the integration, and its result with its sort key.
            access("sorted", P, 0, Per::Particle),
            access("particles", 0, P, Per::Particle),
            access("cell_keys", 0, U32, Per::Particle),
            // Its id, its spin and rest clock (its entries are searched above), and the new
            // history: spin, rest clock and every entry's partner id, and the ξ of the entries
            // it fills (an empty one is its id alone).
            granular("sorted_values", U32, 0, Per::Particle),
            granular("history_in", SPIN + U32, 0, Per::Particle),
            granular("history_out", 0, SPIN + U32 + CONTACT_SLOTS as u64 * U32, Per::Particle),
            granular("history_out", 0, 3 * U32, Per::KeptEntry),
            // A history in two pages (capacities whose history overflows a binding) has each
            // slot's entries in one page or the other: counted above, as the first page's.
            granular("history_in_upper", 0, 0, Per::Particle),
            granular("history_out_upper", 0, 0, Per::Particle),
            // The terrain plane under the particle (4 corners); after the move only where it
            // crossed into another triangle, a few in a hundred a substep (not counted).
            access("heights", 4 * U32, 0, Per::Particle),
            // Read while a deposit is laid, which baking (granular only) does.
            granular("deposit", 4 * U32, 0, Per::Particle),
            access("depth_field", U32, 0, Per::DepthCell),
            // Read only where resistance areas are laid (not counted).
            access("resistance", 0, 0, Per::Particle),
            // The bodies' broad phase: the column's range, before and after the move, where the
            // particle is over the columns (the bodies' own indices not counted).
            access("body_broad", 2 * 2 * U32, 0, Per::BodyColumn),
            // Only touched by particles near a body or leaving the terrain (not counted).
            access("bodies", 0, 0, Per::Particle),
            access("body_planes", 0, 0, Per::Particle),
            access("body_impulses", 0, 0, Per::Particle),
            access("counters", 0, 0, Per::Particle),
        ],
    },
];

/// Bytes read and written by one pass in one substep.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct PassTraffic {
    /// The pass.
    pub pass: &'static str,
    /// Bytes read.
    pub read: u64,
    /// Bytes written.
    pub written: u64,
}

/// Each pass's traffic in one substep of `w`.
pub fn substep_traffic(w: &Workload) -> Vec<PassTraffic> {
    PASSES
        .iter()
        .map(|pass| {
            let (mut read, mut written) = (0, 0);
            for a in pass.accesses.iter().filter(|a| w.granular || !a.granular_only) {
                let units = match a.per {
                    Per::Particle => w.particles,
                    Per::Candidate => w.candidates,
                    Per::StagedSlot => w.staged_slots,
                    Per::Contact => w.contacts,
                    Per::CellLookup => w.cell_lookups,
                    Per::HistoryId => w.history_ids,
                    Per::HistoryFound => w.history_found,
                    Per::KeptEntry => w.history_kept,
                    Per::StagingLookup => w.wrapped_lookups * w.staging as u64,
                    Per::CellMate => w.cell_mates,
                    Per::TableEntry => w.table_entries,
                    Per::DepthCell => 9 * w.particles * w.depth_averaged as u64,
                    Per::DepthParticle => w.particles * w.depth_averaged as u64,
                    Per::KeptKey => w.particles * !w.depth_averaged as u64,
                    Per::BodyColumn => w.body_columns,
                    Per::FlowNeighbour => w.near * w.depth_averaged as u64,
                    Per::NeighbourClock => w.near * w.neighbour_clocks as u64,
                    Per::ClockOnly => w.near.saturating_sub(w.contacts) * w.neighbour_clocks as u64,
                };
                read += a.read * units;
                written += a.written * units;
            }
            PassTraffic { pass: pass.name, read, written }
        })
        .collect()
}
