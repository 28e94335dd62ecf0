//! The uniform neighbour grid (paper Eqs. 1–2): wrapped cell coordinates and linear cell ids.
//!
//! Unlike Eq. 1's plain modulo, each fold of the grid in x and z (the copies of the grid that
//! wrap onto it side by side) lands at its own offset of the wrap in height ([`FOLD_SKEW_X`],
//! [`FOLD_SKEW_Z`]). A flow is a thin sheet over its terrain, and where it runs out on flat
//! ground every fold of it lies at the same height: the plain modulo then stacks them all into
//! the same cells, and each particle's gather visits every fold's particles there. On the runout
//! of `avaframe_sample` at 0.5 m radius (3,600 particles; its sort grid 16 × 64 × 16 cells of
//! 1 m, so the flow lies across tens of folds) the 27 cells around a particle held 45 others on
//! average, where an unwrapped grid holds 5.2; skewed, 9.0 (8.6 with a skew of (17, 29), 12.7
//! with (5, 3)). Within one fold nothing changes: cells x − 1, x, x + 1 of a row share their
//! fold, so their ids stay consecutive.

use bevy::math::{IVec3, UVec3, Vec3, Vec3A};

pub use crate::compute::constants::{FOLD_SKEW_X, FOLD_SKEW_Z};

/// Cells of the sort's grid per particle slot, at least (rounded up to a power of two, so up to
/// twice as many): the cell table, 4 B a cell, is the grid's share of the GPU state. Two a slot
/// would save 8 B a particle but stack a spread flow's folds twice as densely: on the
/// `avaframe_sample` snapshots above the gathers visited 11.9–21.8 candidates a particle with
/// two, 5.5–7.4 with four; the benchmark's dense bed 24.7 and 24.6 at 128 K, 26.9 and 24.9 at
/// 1 M.
pub const CELLS_PER_SLOT: u64 = 4;

/// The longest axis (cells) that [`SimGrid::grown_to`] makes.
pub const MAX_GROWN_AXIS: u32 = 1 << 20;

/// The most cells [`SimGrid::grown_to`] makes (4 GiB of cell table would be past any binding).
pub const MAX_GROWN_CELLS: u64 = 1 << 30;

/// A wrapped uniform grid. Invariant: every dimension is a power of two ≥ 4 (so the 27 cells
/// around any cell are distinct) and `cell_size` ≥ the largest contact distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimGrid {
    /// Cells per axis (powers of two).
    pub dims: UVec3,
    /// Cell edge (m), the largest particle diameter.
    pub cell_size: f32,
}

impl SimGrid {
    /// A grid of `cell_size` cells shaped like `extent` (x, height, z; m) but with about
    /// [`CELLS_PER_SLOT`] cells per particle (and at least 2^16), wrapped where the extent is
    /// larger (Eqs. 1–2), so its memory follows the particle count and not the terrain's size;
    /// far-apart particles that share a wrapped cell are told apart by the distance test. At most
    /// 64 cells high.
    pub fn for_particles(extent: Vec3, cell_size: f32, particles: u64) -> Self {
        let axis = |e: f32, max: u32| ((e / cell_size).ceil().min(max as f32) as u32).next_power_of_two().clamp(4, max);
        let dims = UVec3::new(axis(extent.x, 1 << 20), axis(extent.y, 64), axis(extent.z, 1 << 20));
        Self { dims, cell_size }.wrapped_to((CELLS_PER_SLOT * particles).next_power_of_two().max(1 << 16))
    }

    /// This grid wrapped further, halving the longer of x and z (then y) while it has more than
    /// `cells` cells and an axis above 4.
    fn wrapped_to(mut self, cells: u64) -> Self {
        let dims = &mut self.dims;
        while dims.x as u64 * dims.y as u64 * dims.z as u64 > cells {
            if dims.x.max(dims.z) > 4 {
                if dims.x >= dims.z { dims.x /= 2 } else { dims.z /= 2 }
            } else if dims.y > 4 {
                dims.y /= 2;
            } else {
                break;
            }
        }
        self
    }

    /// The grid a sort of `slots` particle slots uses: this one wrapped to about
    /// [`CELLS_PER_SLOT`] cells per slot, so the cell table, cleared and scanned every substep, follows the slots in use rather
    /// than the capacity.
    pub fn for_slots(&self, slots: u32) -> Self {
        self.wrapped_to((CELLS_PER_SLOT * slots as u64).next_power_of_two())
    }

    /// This grid grown in x and z (never in height) until it has at least `cells` cells, or an
    /// axis of [`MAX_GROWN_AXIS`] or [`MAX_GROWN_CELLS`] in all stop it. Each step doubles the
    /// axis that the wrapping halves first, so wrapping the grown grid back to this one's cell
    /// count or fewer gives exactly the grids this one wraps to: `g.grown_to(c).for_slots(n)`
    /// equals `g.for_slots(n)` whenever the latter has no more cells than `g`.
    /// An invalid grid (see [`SimGrid::validate`]) is returned as it is, for the check to name.
    pub fn grown_to(mut self, cells: u64) -> Self {
        if self.validate().is_err() {
            return self;
        }
        let cells = cells.min(MAX_GROWN_CELLS);
        let dims = &mut self.dims;
        while (dims.x as u64 * dims.y as u64 * dims.z as u64) < cells {
            // `wrapped_to` halves x when x >= z, else z: undo that step, the evener way when
            // x = z (z then x alternate from a square).
            let axis = if dims.x > dims.z || 2 * dims.x == dims.z { &mut dims.x } else { &mut dims.z };
            if *axis >= MAX_GROWN_AXIS {
                break;
            }
            *axis *= 2;
        }
        self
    }

    /// Checks the grid invariants; `Err` names the offending value.
    pub fn validate(&self) -> Result<(), String> {
        for d in self.dims.to_array() {
            if d < 4 || !d.is_power_of_two() {
                return Err(format!("grid dimension {d} must be a power of two >= 4"));
            }
        }
        if self.num_cells_u64() >= 1 << 31 {
            return Err(format!("grid of {} cells is too large (max 2^31)", self.num_cells_u64()));
        }
        if !(self.cell_size.is_finite() && self.cell_size > 0.0) {
            return Err(format!("cell size {} must be finite and > 0", self.cell_size));
        }
        Ok(())
    }

    fn num_cells_u64(&self) -> u64 {
        self.dims.x as u64 * self.dims.y as u64 * self.dims.z as u64
    }

    /// Cells in the wrapped grid.
    pub fn num_cells(&self) -> u32 {
        self.num_cells_u64() as u32
    }

    /// The sort key of a removed particle: one past the last cell, so removed particles sort last.
    pub fn dead_key(&self) -> u32 {
        self.num_cells()
    }

    /// Unwrapped integer cell of a position (Eq. 1 before the modulo), saturating like
    /// `x.floor() as i32` (NaN gives 0). In SIMD lanes: the default x86-64 target lacks SSE4.1's
    /// rounding, so `f32::floor` is a libm call there, where glam's `Vec3A::floor` is SSE2
    /// arithmetic on all three coordinates at once.
    #[inline]
    pub fn cell_coord(&self, p: Vec3) -> IVec3 {
        (Vec3A::from(p) / self.cell_size).floor().as_ivec3()
    }

    /// The wrapped coordinates of a possibly out-of-range cell coordinate: x and z modulo the
    /// grid, y shifted by its fold's skew first (twin of `wrapped_cell` in
    /// common.wgsl).
    #[inline]
    pub fn wrapped(&self, c: IVec3) -> UVec3 {
        // The fold: the coordinate's floor division by the (power-of-two) dimension.
        let (fx, fz) = (c.x >> self.dims.x.trailing_zeros(), c.z >> self.dims.z.trailing_zeros());
        let y = c.y.wrapping_add(fx.wrapping_mul(FOLD_SKEW_X)).wrapping_add(fz.wrapping_mul(FOLD_SKEW_Z));
        (IVec3::new(c.x, y, c.z) & (self.dims.as_ivec3() - IVec3::ONE)).as_uvec3()
    }

    /// Linear id (Eq. 2) of a possibly out-of-range cell coordinate, wrapped ([`SimGrid::wrapped`]).
    #[inline]
    pub fn cell_id(&self, c: IVec3) -> u32 {
        let g = self.wrapped(c);
        g.x + g.y * self.dims.x + g.z * self.dims.x * self.dims.y
    }
}
