//! The CPU oracle and fallback: the GPU pipeline's steps in plain Rust (rayon), with the same data
//! layout and the same order of operations, so tests can hold the kernels to it and machines
//! without compute shaders can still simulate. Its gathers visit each particle's partners from
//! Verlet lists ([`lists`]) where the kernels scan the 27 cells, in the same order and to the
//! same result.
//!
//! Internal, hidden from the documentation: the building blocks this crate's tests, benchmark and
//! scenario runner drive directly; not a stable API.

use bevy::math::{IVec2, IVec3, Vec2, Vec3, Vec3A, Vec4, Vec4Swizzles};
use rayon::prelude::*;

pub mod lanes;
pub mod lists;
pub mod staging;

use self::lists::{NeighbourLists, PairContact};
use super::bake::{depth_counts, held_rest, rest_time};
use super::bodies::contact::{ImpulseSums, bodies_project, bodies_velocity};
use super::bodies::layout::BodyImpulse;
use super::bodies::scene::BodyScene;
use super::deposit::SnowDeposit;
use super::grid::SimGrid;
use super::layout::{
    Blast, CONTACT_GRANULAR, CONTACT_SLOTS, ContactSlot, DEPTH_QUANTUM, FRICTION_COULOMB, FRICTION_SAMOSAT, FRICTION_VISCOUS, FRICTION_VOELLMY, Particle,
    ParticleHistory, REMOVAL_NON_FINITE, REMOVAL_OUTSIDE, SAMOSAT_B, SAMOSAT_KAPPA, SAMOSAT_R, SAMOSAT_RS0, SimUniform, StepCounters, TANGENTIAL_DAMPING,
    ZONE_COUNTED, ZoneRemovals, zone_place,
};
use super::response::{CONTACT_SKIN, normal_response};
use crate::compute::constants::{NEIGHBOUR_REACH, SPAN_SLACK, STEP_TILE};
use crate::terrain::{PlaneCache, TerrainPlanes};

/// Whether a particle takes part in contacts (twin of `in_grid` in common.wgsl).
#[inline]
pub fn in_grid(p: &Particle) -> bool {
    p.is_alive() && p.position().is_finite() && p.velocity().is_finite()
}

/// Where a particle at `pa` of radius `ra` touches `b`: the unit normal from `b` to it and the
/// centre distance, or `None` when they do not touch or coincide (twin of `touching` in
/// forces.wgsl).
#[inline]
fn touching(pa: Vec3A, ra: f32, b: &Particle) -> Option<(Vec3A, f32)> {
    let d = pa - Vec3A::from_vec4(b.pos_radius);
    let dist2 = d.dot(d);
    let reach = ra + b.pos_radius.w;
    if !(dist2 < reach * reach && dist2 > 1e-12) {
        return None;
    }
    let dist = dist2.sqrt();
    Some((d / dist, dist))
}

/// Force on a particle at `pa` with velocity `va` and radius `ra` from `b` (Eqs. 3–11), in SIMD
/// lanes (`Vec3A`); the same operations as `contact_force` in forces.wgsl.
#[inline]
pub fn contact_force(u: &SimUniform, pa: Vec3A, va: Vec3A, ra: f32, b: &Particle) -> Vec3A {
    let Some((n, dist)) = touching(pa, ra, b) else {
        return Vec3A::ZERO;
    };
    let d = pa - Vec3A::from_vec4(b.pos_radius);
    let reach = ra + b.pos_radius.w;
    let dv = Vec3A::from_vec4(b.vel_inv_mass) - va;
    let dv_t = dv - dv.dot(n) * n;
    u.spring * (reach - dist) * n + u.damping * dv + u.shear * dv_t - u.attraction * d
}

/// One granular contact's effect on a particle (see [`granular_force`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GranularContact {
    /// Force on the particle (N).
    pub force: Vec3A,
    /// n × F_t (N): the tangential force's torque about a centre r behind the contact point is
    /// −r·twist, the same vector for both particles of a pair (see [`GranularContact::torque`]).
    pub twist: Vec3A,
    /// The contact's new tangential displacement ξ (m).
    pub xi: Vec3A,
    /// Normal force F_n ≥ 0 (N), which bounds the rolling resistance.
    pub normal: f32,
}

/// Granular contact of a particle at `pa` (velocity `va`, spin `wa`, radius `ra`, inverse mass
/// `inv_ma`) with `b` (spin `wb`); `None` when they do not touch. The tangential velocity is
/// that of the contact point, spins included. `xi_old` looks up ξ of the last substep (zero for
/// a new contact). The same operations as `granular_force` in forces.wgsl.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn granular_force(
    u: &SimUniform,
    pa: Vec3A,
    va: Vec3A,
    wa: Vec3A,
    ra: f32,
    inv_ma: f32,
    b: &Particle,
    wb: Vec3A,
    xi_old: impl FnOnce() -> Vec3A,
) -> Option<GranularContact> {
    let (n, dist) = touching(pa, ra, b)?;
    let d = pa - Vec3A::from_vec4(b.pos_radius);
    let rb = b.pos_radius.w;
    let reach = ra + rb;
    let v = va - Vec3A::from_vec4(b.vel_inv_mass) - (ra * wa + rb * wb).cross(n);
    let vn = v.dot(n);
    let vt = v - vn * n;
    let eta_n = 2.0 * u.damping_ratio * (u.spring / (inv_ma + b.vel_inv_mass.w)).sqrt();
    let f_n = (u.spring * (reach - dist) - eta_n * vn).max(0.0);
    let mut xi = xi_old();
    let len = xi.length();
    xi -= xi.dot(n) * n;
    let turned = xi.length();
    if turned > 0.0 {
        xi *= len / turned;
    }
    xi += vt * u.dt;
    let k_t = u.tangential_ratio * u.spring;
    let eta_t = TANGENTIAL_DAMPING * eta_n;
    let mut f_t = -k_t * xi - eta_t * vt;
    let cap = u.particle_friction * f_n;
    let f_t_len = f_t.length();
    if f_t_len > cap {
        f_t *= cap / f_t_len;
        xi = -(f_t + eta_t * vt) / k_t;
    }
    Some(GranularContact { force: f_n * n + f_t - u.attraction * d, twist: n.cross(f_t), xi, normal: f_n })
}

impl GranularContact {
    /// Torque of the tangential force about the centre of the particle of radius `r` (N·m).
    #[inline]
    pub fn torque(&self, r: f32) -> Vec3A {
        -r * self.twist
    }

    /// The same contact seen from the partner: every vector negated (n and F_t both turn, so
    /// the twist n × F_t does not). In IEEE arithmetic this is, up to the sign of zeros,
    /// exactly what the partner's own evaluation gives, since each of its operations is the same
    /// operation on negated operands.
    #[inline]
    pub fn mirrored(&self) -> Self {
        Self { force: -self.force, twist: self.twist, xi: -self.xi, normal: self.normal }
    }
}

/// What resists a particle's rolling this substep, summed over its contacts (and the ground).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RollingSums {
    /// Largest resisting torque, Σ μ_r·r_eff·F_n (N·m).
    pub budget: f32,
    /// Σ F_n·ω_partner (N·rad/s).
    pub weighted_spin: Vec3A,
    /// Σ F_n (N).
    pub weight: f32,
}

/// The most torque (N·m) a contact of normal force `normal` (N) between radii `ra` and `rb` (m)
/// resists rolling with: μ_r·r_eff·F_n, r_eff = ra·rb/(ra + rb). The same bits from either side
/// of the pair, so that a pair's is computed once (twin of `rolling_budget` in forces.wgsl).
#[inline]
pub fn rolling_budget(u: &SimUniform, normal: f32, ra: f32, rb: f32) -> f32 {
    u.rolling_friction * (ra * rb / (ra + rb)) * normal
}

/// Whether a particle at `pa` of radius `ra` and one at `pb` of radius `rb` lie within
/// [`NEIGHBOUR_REACH`] of each other (what a rest clock and a flow mean read): the same answer
/// from either side.
#[inline]
pub fn within_reach(pa: Vec3A, ra: f32, pb: Vec3A, rb: f32) -> bool {
    let reach = NEIGHBOUR_REACH * (ra + rb);
    (pa - pb).length_squared() < reach * reach
}

impl RollingSums {
    /// Adds a contact with normal force `normal` against a partner of spin `spin`, radii `ra`, `rb`.
    #[inline]
    pub fn add(&mut self, u: &SimUniform, normal: f32, spin: Vec3A, ra: f32, rb: f32) {
        self.add_contact(rolling_budget(u, normal, ra, rb), normal, spin);
    }

    /// Adds a contact whose [`rolling_budget`] is `budget`, of normal force `normal`, against a
    /// partner of spin `spin`.
    #[inline]
    pub fn add_contact(&mut self, budget: f32, normal: f32, spin: Vec3A) {
        self.budget += budget;
        self.weighted_spin += normal * spin;
        self.weight += normal;
    }

    /// Adds the ground under a particle of radius `r` bearing `support` N (its spin is zero).
    #[inline]
    pub fn add_ground(&mut self, u: &SimUniform, support: f32, r: f32) {
        self.budget += u.rolling_friction * r * support;
        self.weight += support;
    }
}

/// The weight (N) a particle of inverse mass `inv_mass` rests on `plane` with, when it touches it
/// (within r·CONTACT_SKIN); 0 otherwise (twin of `ground_support` in terrain.wgsl).
pub fn ground_support(u: &SimUniform, plane: Vec4, pos: Vec3, r: f32, inv_mass: f32) -> f32 {
    let (n, dist) = signed_distance(plane, pos);
    if dist < r * CONTACT_SKIN { (-u.gravity.dot(n)).max(0.0) / inv_mass } else { 0.0 }
}

/// The spin after this substep (twin of `spin_response` in forces.wgsl): the torque's angular
/// acceleration (I = 2/5·m·r², a solid sphere), then rolling resistance as a Coulomb slider that
/// takes up to budget·Δt/I off the spin relative to a reference: the mean of the particle's own
/// spin and its partners' F_n-weighted mean spin (the ground's is zero), all from the last
/// substep. So a particle whose torques stay within the budget does not roll at all (no creep),
/// a rigidly turning cluster is not braked, and two touching particles meet at their mean spin
/// instead of swapping spins every substep (which a partners-only reference would do).
pub fn spin_response(u: &SimUniform, spin: Vec3A, torque: Vec3A, rolling: &RollingSums, inv_mass: f32, r: f32) -> Vec3A {
    let inv_inertia = 2.5 * inv_mass / (r * r);
    let trial = spin + torque * (inv_inertia * u.dt);
    if rolling.weight <= 0.0 {
        return trial;
    }
    let reference = 0.5 * (spin + rolling.weighted_spin / rolling.weight);
    let relative = trial - reference;
    let len = relative.length();
    let stop = rolling.budget * inv_inertia * u.dt;
    if len <= stop { reference } else { reference + relative * ((len - stop) / len) }
}

/// Velocity change (m/s) a blast gives a particle at `pos` of inverse mass `inv_mass` (twin of
/// `blast_push` in blast.wgsl).
pub fn blast_push(b: &Blast, pos: Vec3, inv_mass: f32) -> Vec3 {
    let d = pos - b.center_radius.truncate();
    let dist = d.length();
    let r = b.center_radius.w;
    if dist >= r {
        return Vec3::ZERO;
    }
    let dir = if dist > 1e-6 { d / dist } else { Vec3::Y };
    dir * (b.impulse * (1.0 - dist / r) * inv_mass)
}

/// Where the entry for `partner` (slot + 1) lies among `remembered`, if it has one; `read` is
/// called for each partner id the search reads (the traffic model counts them; the step passes a
/// call that does nothing, so that it pays nothing for the count). Entries fill from the front,
/// so the first empty one ends them, and a partner has one entry at most, so the search may start
/// at any `cursor` up to the entries' count: it reads from there to the end, then from the front
/// up to `cursor`. Twin of `remembered_xi` in forces.wgsl.
#[inline(always)]
pub fn find_remembered(remembered: &[ContactSlot; CONTACT_SLOTS], partner: u32, cursor: usize, mut read: impl FnMut()) -> Option<usize> {
    let mut i = cursor;
    while i < CONTACT_SLOTS {
        read();
        match remembered[i].partner {
            id if id == partner => return Some(i),
            0 => break,
            _ => i += 1,
        }
    }
    i = 0;
    while i < cursor.min(CONTACT_SLOTS) {
        read();
        if remembered[i].partner == partner {
            return Some(i);
        }
        i += 1;
    }
    None
}

/// ξ of the contact of the particle of slot `mine` with that of slot `partner` (both in the order
/// of the last substep) as it left the last substep, from its owner's `history` (see
/// [`ContactSlot`]): as remembered where the particle owned it, negated where its partner did
/// (ξ is antisymmetric), `None` where neither remembered it; `read` is called for each id the
/// search reads ([`find_remembered`]). The particle's own entries are searched from `cursor`,
/// which is left just past the entry found (a substep meets its contacts in nearly the order of
/// the last), the partner's from the front.
#[inline(always)]
pub fn search_contact(history: &[ParticleHistory], (mine, cursor): (u32, &mut usize), partner: u32, read: impl FnMut()) -> Option<Vec3A> {
    if mine < partner {
        let own = &history[mine as usize].contacts;
        let found = find_remembered(own, partner + 1, *cursor, read);
        *cursor = found.map_or(*cursor, |i| i + 1);
        found.map(|i| Vec3A::from_array(own[i].xi))
    } else {
        let theirs = &history[partner as usize].contacts;
        let found = find_remembered(theirs, mine + 1, 0, read);
        found.map(|i| -Vec3A::from_array(theirs[i].xi))
    }
}

/// ξ of the contact as [`search_contact`] finds it, zero where neither remembered it.
#[inline]
fn remembered(history: &[ParticleHistory], mine: (u32, &mut usize), partner: u32) -> Vec3A {
    search_contact(history, mine, partner, || ()).unwrap_or(Vec3A::ZERO)
}

/// The sorted slots of cell `c` from every cell's first slot `cell_start` (twin of `cell_range` in
/// grid.wgsl).
#[inline]
pub fn cell_range(cell_start: &[u32], c: u32) -> std::ops::Range<usize> {
    cell_start[c as usize] as usize..cell_start[c as usize + 1] as usize
}

/// What of the 27 cells around a point can hold a particle within a reach of it: the squared
/// gaps, in cells, from the point to its cell's lower and upper faces (each [`SPAN_SLACK`]
/// nearer) and the reach in cells, squared. Twin of `Span` in grid.wgsl.
struct Span {
    below: Vec3,
    above: Vec3,
    reach2: f32,
}

impl Span {
    #[inline]
    fn new(grid: &SimGrid, p: Vec3, home: IVec3, reach: f32) -> Self {
        let q = p / grid.cell_size;
        let f = q - home.as_vec3();
        let slack = SPAN_SLACK * (1.0 + q.abs().max_element());
        let below = (f - slack).max(Vec3::ZERO);
        let above = (Vec3::ONE - f - slack).max(Vec3::ZERO);
        let r = reach / grid.cell_size;
        Self { below: below * below, above: above * above, reach2: r * r }
    }

    /// The x offsets lo ..= hi of the cells of the row (dy, dz) within reach, if any (twin of
    /// `row_span`).
    #[inline]
    fn row(&self, dy: i32, dz: i32) -> Option<(i32, i32)> {
        let gap = |o: i32, below: f32, above: f32| {
            if o < 0 {
                below
            } else if o > 0 {
                above
            } else {
                0.0
            }
        };
        let yz = gap(dy, self.below.y, self.above.y) + gap(dz, self.below.z, self.above.z);
        let (lo, hi) = (if yz + self.below.x < self.reach2 { -1 } else { 0 }, if yz + self.above.x < self.reach2 { 1 } else { 0 });
        (yz < self.reach2).then_some((lo, hi))
    }
}

/// Whether the gathers under `u` read a particle's neighbourhood ([`NEIGHBOUR_REACH`]) besides
/// its contacts: for a depth-averaged law's column velocity, and for the granular rest clocks
/// while baking counts rest (`bake_speed` > 0; else every clock is 0 after the substep whatever
/// its neighbours', see [`rest_time`]). Twin of `reads_neighbourhood` in forces.wgsl.
#[inline]
pub fn reads_neighbourhood(u: &SimUniform) -> bool {
    depth_averaged(u) || (u.contact_model == CONTACT_GRANULAR && u.bake_speed > 0.0)
}

/// The largest distance (m) at which a particle of radius `ra` meets another under `u`'s contact
/// law (the largest radius is half a cell): the contact's, or the neighbourhood's where the
/// gathers read it ([`reads_neighbourhood`]). Twin of `gather_reach` in forces.wgsl.
#[inline]
pub fn gather_reach(u: &SimUniform, ra: f32) -> f32 {
    (if reads_neighbourhood(u) { NEIGHBOUR_REACH } else { 1.0 }) * (ra + 0.5 * u.cell_size)
}

/// Calls `visit` with the sorted slots of those of the 27 cells around `p` that can hold a
/// particle within `reach` m of it, as up to 9 rows (z, then y) of up to three cells (x − 1, x,
/// x + 1): one range per row when their ids are consecutive, else one per cell (twin of
/// `row_pieces` and `row_piece` in grid.wgsl). The slots come in the order of a visit of the
/// cells one by one (z, then y, then x; within a cell by sorted slot); the cells skipped hold
/// no particle within `reach`.
#[inline]
pub fn for_each_row_piece(grid: &SimGrid, cell_start: &[u32], p: Vec3, reach: f32, mut visit: impl FnMut(std::ops::Range<usize>)) {
    for_each_keyed_row_piece(grid, cell_start, p, reach, |_, range| visit(range));
}

/// Whether the cells x − 1, x, x + 1 of every row around `home` have consecutive ids (x − 1 and
/// x + 1 do not wrap); twin of `rows_contiguous` in grid.wgsl.
#[inline]
pub fn rows_contiguous(grid: &SimGrid, home: IVec3) -> bool {
    let gx = home.x & (grid.dims.x as i32 - 1);
    gx >= 1 && gx + 1 < grid.dims.x as i32
}

/// [`for_each_row_piece`], with each piece's staging key (< `STAGE_KEYS`, twin of
/// `stage_key` in stage.wgsl): pieces of one key lie in one interval of the cell order whose
/// particles sit near the particle's own cell, so a tile's pieces of one key span few slots.
#[inline]
pub fn for_each_keyed_row_piece(grid: &SimGrid, cell_start: &[u32], p: Vec3, reach: f32, mut visit: impl FnMut(usize, std::ops::Range<usize>)) {
    let home = grid.cell_coord(p);
    let span = Span::new(grid, p, home, reach);
    let contiguous = rows_contiguous(grid, home);
    let g = grid.wrapped(home).as_ivec3();
    let wraps = |c: i32, axis: u32| (c < 0 || c >= axis as i32) as usize;
    for dz in -1..=1 {
        for dy in -1..=1 {
            let Some((lo, hi)) = span.row(dy, dz) else { continue };
            let key = ((dz + 1) * 3 + dy + 1) as usize * 8 + wraps(g.y + dy, grid.dims.y) * 4 + wraps(g.z + dz, grid.dims.z) * 2;
            if contiguous {
                let first = grid.cell_id(home + IVec3::new(-1, dy, dz)) as usize;
                visit(key, cell_start[first + (lo + 1) as usize] as usize..cell_start[first + (hi + 2) as usize] as usize);
            } else {
                for dx in lo..=hi {
                    visit(key + wraps(g.x + dx, grid.dims.x), cell_range(cell_start, grid.cell_id(home + IVec3::new(dx, dy, dz))));
                }
            }
        }
    }
}

/// The unit normal of `plane` and the signed distance of `pos` from it (Eq. 13).
fn signed_distance(plane: Vec4, pos: Vec3) -> (Vec3, f32) {
    let n = plane.xyz();
    (n, n.dot(pos) - plane.w)
}

/// Whether the friction law is depth-averaged (Voellmy, samosAT), so the step reads the flow
/// depth field (twin of `depth_averaged` in common.wgsl).
pub fn depth_averaged(u: &SimUniform) -> bool {
    u.friction_law == FRICTION_VOELLMY || u.friction_law == FRICTION_SAMOSAT
}

/// The flow depth field: counts of [`DEPTH_QUANTUM`] per terrain cell, cleared around every
/// particle and summed, as the GPU's hash and cells passes do (twins of their depth parts).
pub fn build_depth(u: &SimUniform, particles: &[Particle], depth: &mut Vec<u32>) {
    let cells = (u.terrain_dims[0] * u.terrain_dims[1]) as usize;
    if depth.len() != cells {
        *depth = vec![0; cells];
    }
    let live = || particles.iter().filter(|p| in_grid(p));
    for p in live() {
        if let Some(c) = depth_cell(u, p.position()) {
            for (dx, dz) in (-1..=1).flat_map(|dz| (-1..=1).map(move |dx| (dx, dz))) {
                if let Some(k) = depth_index(u, c + IVec2::new(dx, dz)) {
                    depth[k] = 0;
                }
            }
        }
    }
    for p in live() {
        if let Some(k) = depth_cell(u, p.position()).and_then(|c| depth_index(u, c)) {
            depth[k] += depth_counts(u, p);
        }
    }
}

/// The terrain cell under a position, if within the extent (twin of `depth_cell`).
pub(crate) fn depth_cell(u: &SimUniform, p: Vec3) -> Option<IVec2> {
    // Checked before flooring: for f ≥ 0 truncation is the floor, with no libm call.
    let f = (Vec2::new(p.x, p.z) - Vec2::from_array(u.terrain_origin)) / u.terrain_cell;
    (f.x >= 0.0 && f.y >= 0.0 && f.x < u.terrain_dims[0] as f32 && f.y < u.terrain_dims[1] as f32).then(|| f.as_ivec2())
}

/// Index of a terrain cell, if on the terrain (twin of `depth_index`).
pub(crate) fn depth_index(u: &SimUniform, c: IVec2) -> Option<usize> {
    let (w, d) = (u.terrain_dims[0] as i32, u.terrain_dims[1] as i32);
    (c.x >= 0 && c.y >= 0 && c.x < w && c.y < d).then(|| (c.y * w + c.x) as usize)
}

/// Slope-normal flow thickness (m) at `p` on a plane with `n_y` = cos θ (twin of `flow_depth`
/// in terrain.wgsl): the mean over the 3 × 3 terrain cells around it.
pub fn flow_depth(u: &SimUniform, depth: &[u32], p: Vec3, n_y: f32) -> f32 {
    flow_column(u, depth, p, n_y).thickness
}

/// The flow depth field around a particle: what the depth-averaged laws read.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FlowColumn {
    /// Mean slope-normal thickness over the 3 × 3 terrain cells around it (m).
    pub thickness: f32,
    /// The thickest of them (m): the column's reach, which the mean understates at the flow's
    /// edges and beside walls.
    pub reach: f32,
    /// The thickness's horizontal gradient (∂h/∂x, ∂h/∂z; dimensionless): central differences
    /// across the 3 × 3 cells, averaged over their three rows (cells off the terrain count 0).
    pub gradient: Vec2,
}

/// The flow column around `p` on a plane with `n_y` = cos θ. Twin of `flow_column` in
/// terrain.wgsl.
pub fn flow_column(u: &SimUniform, depth: &[u32], p: Vec3, n_y: f32) -> FlowColumn {
    let Some(c) = depth_cell(u, p) else {
        return FlowColumn::default();
    };
    let (mut volume, mut deepest, mut slope) = (0.0f32, 0.0f32, Vec2::ZERO);
    for (dx, dz) in (-1..=1).flat_map(|dz| (-1..=1).map(move |dx| (dx, dz))) {
        if let Some(k) = depth_index(u, c + IVec2::new(dx, dz)) {
            let count = depth[k] as f32;
            volume += count;
            deepest = deepest.max(count);
            slope += Vec2::new(dx as f32, dz as f32) * count;
        }
    }
    let thickness = DEPTH_QUANTUM / (u.terrain_cell * u.terrain_cell) * n_y;
    FlowColumn { thickness: volume / 9.0 * thickness, reach: deepest * thickness, gradient: slope * (thickness / (6.0 * u.terrain_cell)) }
}

/// Basal deceleration (m/s²) of the depth-averaged laws (Voellmy, samosAT) at speed `speed`,
/// flow depth `h` and g·cos θ = `g_n` (twin of `basal_deceleration` in terrain.wgsl).
pub fn basal_deceleration(u: &SimUniform, speed: f32, h: f32, g_n: f32) -> f32 {
    if u.friction_law == FRICTION_VOELLMY {
        return u.coulomb_mu * g_n + u.gravity.length() * speed * speed / (u.voellmy_xi * h.max(1e-3));
    }
    let hr = h.max(SAMOSAT_R);
    let rs = speed * speed / (g_n * hr).max(1e-6);
    let log_law = (hr / SAMOSAT_R).ln() / SAMOSAT_KAPPA + SAMOSAT_B;
    u.coulomb_mu * (1.0 + SAMOSAT_RS0 / (SAMOSAT_RS0 + rs)) * g_n + speed * speed / (hr * log_law * log_law)
}

/// The resistance coefficient (c_res, dimensionless) of the terrain cell under `p` in a field of
/// one per terrain cell (empty: none). Twin of `resistance_at` in terrain.wgsl.
pub fn resistance_at(u: &SimUniform, resistance: &[f32], p: Vec3) -> f32 {
    if resistance.is_empty() {
        return 0.0;
    }
    depth_cell(u, p).and_then(|c| depth_index(u, c)).map_or(0.0, |k| resistance[k])
}

/// Terrain velocity response (Eqs. 14–15) against `plane`, the terrain's plane under the
/// particle's current position. `past` holds the particle's velocity at the start of the substep
/// and its neighbourhood's mean velocity then (see [`NEIGHBOUR_REACH`]). Voellmy and samosAT act
/// on every particle of the column, against the neighbourhood's motion (see `terrain_velocity`
/// in terrain.wgsl), and push it down the flow depth's gradient by the earth pressure
/// (`SimUniform::earth_pressure`, where > 0); `fields` are the flow depth field and the
/// resistance areas' coefficients (see [`resistance_at`]).
pub fn terrain_velocity(u: &SimUniform, plane: Vec4, fields: (&[u32], &[f32]), pos: Vec3, vel: Vec3, past: (Vec3, Vec3), r: f32) -> Vec3 {
    let (depth, resistance) = fields;
    let (before, flow) = past;
    let (n, dist) = signed_distance(plane, pos);
    let mut v = vel;
    if dist < r + u.attraction_range {
        v -= u.terrain_attraction * u.dt * n;
    }
    if dist < r * CONTACT_SKIN {
        let vn = v.dot(n);
        let mut vt = v - vn * n;
        let (vn_out, impulse) = normal_response(vn, before.dot(n), dist - r, u.restitution, u.dt);
        let speed = vt.length();
        let loss = if u.friction_law == FRICTION_VISCOUS {
            speed * (1.0 - 1.0 / (1.0 + u.friction * u.dt))
        } else if u.friction_law == FRICTION_COULOMB {
            u.coulomb_mu * impulse
        } else {
            0.0
        };
        if speed > 0.0 {
            vt *= (speed - loss).max(0.0) / speed;
        }
        v = vt + vn_out * n;
    }
    if depth_averaged(u) {
        let column = flow_column(u, depth, pos, n.y);
        let (h, reach) = (column.thickness, column.reach);
        if dist < reach + r {
            // The column's velocity: its neighbourhood's mean, moved on by this particle's own
            // change this substep (so a column that friction holds stays exactly at rest).
            let mean = flow + (v - before);
            let mean_t = mean - mean.dot(n) * n;
            let speed = mean_t.length();
            let g_n = (-u.gravity.dot(n)).max(0.0);
            let drag = resistance_at(u, resistance, pos) * speed * speed / h.max(1e-3);
            let loss = ((basal_deceleration(u, speed, h, g_n) + drag) * u.dt).min(speed);
            if speed > 0.0 {
                v -= mean_t * (loss / speed);
            }
            if u.earth_pressure > 0.0 {
                // The shallow flow's pressure gradient, −k·g·cos θ·∇h along the slope.
                let grad = Vec3::new(column.gradient.x, 0.0, column.gradient.y);
                v -= (grad - grad.dot(n) * n) * (u.earth_pressure * g_n * u.dt);
            }
        }
    }
    v
}

/// Penetration resolution (Eq. 13): moves the particle out of `plane` along n̂ by r − Δc.
pub fn terrain_project(plane: Vec4, pos: Vec3, r: f32) -> Vec3 {
    let (n, dist) = signed_distance(plane, pos);
    if dist < r { pos + (r - dist) * n } else { pos }
}

/// What a substep's gathers visit (see [`CpuSim::gather_counts`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GatherCounts {
    /// Neighbour candidates, each particle itself excepted.
    pub candidates: u64,
    /// Candidates that touch, each contact counted from both sides.
    pub contacts: u64,
    /// Candidates within [`NEIGHBOUR_REACH`]·(r_a + r_b): those
    /// whose velocity or rest clock a law that reads the neighbourhood reads
    /// ([`reads_neighbourhood`]), each pair counted from both sides.
    pub near: u64,
    /// Cell table entries read.
    pub lookups: u64,
    /// Of those, the entries read by particles whose rows are not contiguous
    /// ([`rows_contiguous`]): a staging step's gather reads them again, where it holds the
    /// others' rows from the staging.
    pub wrapped_lookups: u64,
    /// The candidates whose positions a staging step reads from its tile's staged copy
    /// ([`staging`]), not from storage.
    pub staged_candidates: u64,
    /// The slots a staging step's tiles stage, summed over tiles.
    pub staged_slots: u64,
    /// With the granular law, the partner ids its contacts' searches of the last history read
    /// ([`find_remembered`]: a particle's own entries from its cursor, its partner's from the
    /// front).
    pub history_ids: u64,
    /// With the granular law, the contacts whose ξ those searches found (and read).
    pub history_found: u64,
    /// With the granular law, the entries the new history fills: the contacts each particle owns
    /// (its partner's slot is the higher), at most [`CONTACT_SLOTS`] a particle.
    pub history_kept: u64,
}

/// The particle state and grid arrays of the CPU path.
#[derive(Clone, Debug)]
pub struct CpuSim {
    /// The grid at capacity.
    pub grid: SimGrid,
    /// The grid of the last [`CpuSim::build_grid`], for the slots then in use
    /// ([`SimGrid::for_slots`]): what `keys` and `cell_start` index.
    pub sort_grid: SimGrid,
    pub capacity: u32,
    /// Canonical particles, in the grid order of the last step.
    pub particles: Vec<Particle>,
    /// Sorted (cell id, particle index) pairs of the last sort.
    pub keys: Vec<u32>,
    pub values: Vec<u32>,
    /// Every cell's first sorted slot, then the live count: cell c holds
    /// `cell_start[c]..cell_start[c + 1]` (the GPU's cell table, less its removed counts).
    pub cell_start: Vec<u32>,
    pub counters: StepCounters,
    /// The removals of each zone's particles by place ([`zone_place`] of their tags; empty
    /// until the first, then [`ZONE_COUNTED`] long). Twin of the zones' part of the GPU's
    /// counters.
    zone_removals: Vec<ZoneRemovals>,
    /// The flow depth field of the last substep with a depth-averaged law (see [`build_depth`]).
    pub depth: Vec<u32>,
    /// The granular law's history (spin and contacts), one per slot of `particles`.
    pub history: Vec<ParticleHistory>,
    /// Resistance areas: a drag coefficient c_res per terrain cell (empty: none), adding
    /// c_res·u²/h to the depth-averaged laws' basal deceleration.
    pub resistance: Vec<f32>,
    /// A u32 tag per slot of `particles` that follows its particle through the reorder (0 unless
    /// given to [`CpuSim::append_tagged`]; twin of the GPU's `tags.wgsl`).
    pub tags: Vec<u32>,
    /// The contact law the history belongs to.
    contact_model: u32,
    /// The rigid bodies of this frame (empty: none).
    pub bodies: std::sync::Arc<BodyScene>,
    /// Impulse sums per body slot since the last [`CpuSim::take_impulses`].
    pub impulses: Vec<BodyImpulse>,
    /// The baked snow (see [`CpuSim::bake`]); the step collides with its surface while it lies on
    /// the terrain it is given.
    pub deposit: SnowDeposit,
    sorted: Vec<Particle>,
    /// Verlet lists for the gathers ([`lists`]); on unless turned off.
    pub lists: NeighbourLists,
    /// The granular law's spin (xyz, rad/s) and rest time (w, s) of the last substep in the
    /// sorted order: what the gather reads of a partner's history, 16 bytes a particle instead
    /// of its whole 256-byte history.
    spin_rest: Vec<Vec4>,
    /// The sort key of each slot of `particles` (its cell, or the dead key), kept for the next
    /// substep.
    slot_keys: Vec<u32>,
    /// The particles and history the last substep replaced, kept to be written by the next.
    spare: (Vec<Particle>, Vec<ParticleHistory>, Vec<u32>),
    /// The paper's law's force of each pair of the lists this substep
    /// ([`NeighbourLists::pair_forces`]), while `pairs_evaluated`.
    pair_forces: Vec<Vec3A>,
    /// The granular law's contact of each pair of the lists this substep
    /// ([`NeighbourLists::granular_pairs`]), while `pairs_evaluated`.
    pair_contacts: Vec<PairContact>,
    pairs_evaluated: bool,
}

impl CpuSim {
    pub fn new(grid: SimGrid, capacity: u32) -> Self {
        Self {
            grid,
            sort_grid: grid,
            capacity,
            particles: Vec::new(),
            keys: Vec::new(),
            values: Vec::new(),
            cell_start: Vec::new(),
            counters: StepCounters::default(),
            zone_removals: Vec::new(),
            depth: Vec::new(),
            history: Vec::new(),
            tags: Vec::new(),
            resistance: Vec::new(),
            contact_model: 0,
            bodies: Default::default(),
            impulses: Vec::new(),
            deposit: SnowDeposit::default(),
            sorted: Vec::new(),
            lists: NeighbourLists::new(),
            spin_rest: Vec::new(),
            slot_keys: Vec::new(),
            spare: Default::default(),
            pair_forces: Vec::new(),
            pair_contacts: Vec::new(),
            pairs_evaluated: false,
        }
    }

    /// The particles in the grid order of the last [`CpuSim::build_grid`] (what the cell ranges index).
    pub fn sorted(&self) -> &[Particle] {
        &self.sorted
    }

    /// Appends particles up to the capacity; returns how many were taken.
    pub fn append(&mut self, new: &[Particle]) -> usize {
        let room = (self.capacity as usize).saturating_sub(self.particles.len());
        let taken = room.min(new.len());
        self.lists.invalidate();
        self.particles.extend_from_slice(&new[..taken]);
        self.history.resize(self.particles.len(), ParticleHistory::default());
        self.tags.resize(self.particles.len(), 0);
        taken
    }

    /// Replaces the whole state with one taken from a run with contact law `contact_model` (see
    /// [`super::headless::SimState`]): particles, history and tags of equal length (`Err`
    /// otherwise, nothing replaced), within the capacity, and the counters.
    pub fn restore(
        &mut self,
        contact_model: u32,
        particles: &[Particle],
        history: &[ParticleHistory],
        tags: &[u32],
        counters: StepCounters,
    ) -> Result<(), String> {
        let n = particles.len();
        if n > self.capacity as usize || tags.len() != n || !(history.len() == n || history.is_empty()) {
            return Err(format!("{n} particles, {} history entries and {} tags for {} slots", history.len(), tags.len(), self.capacity));
        }
        self.lists.invalidate();
        self.particles = particles.to_vec();
        self.history = if history.is_empty() { vec![ParticleHistory::default(); n] } else { history.to_vec() };
        self.tags = tags.to_vec();
        self.counters = counters;
        self.contact_model = contact_model;
        Ok(())
    }

    /// As [`CpuSim::append`], with a tag for each particle.
    pub fn append_tagged(&mut self, new: &[Particle], tags: &[u32]) -> usize {
        let first = self.particles.len();
        let taken = self.append(&new[..new.len().min(tags.len())]);
        self.tags[first..first + taken].copy_from_slice(&tags[..taken]);
        taken
    }

    /// Applies blasts to every live particle (what the GPU's blast pass does).
    pub fn apply_blasts(&mut self, blasts: &[Blast]) {
        if blasts.is_empty() {
            return;
        }
        self.particles.par_iter_mut().filter(|p| p.is_alive()).for_each(|p| {
            let mut v = p.velocity();
            for b in blasts {
                v += blast_push(b, p.position(), p.vel_inv_mass.w);
            }
            p.vel_inv_mass = v.extend(p.vel_inv_mass.w);
        });
    }

    /// Drops the removed particles at the end of the slots (where the sort puts them) and their
    /// history, so the next particles take those slots.
    pub fn trim_removed(&mut self) {
        let kept = self.particles.iter().rposition(Particle::is_alive).map_or(0, |i| i + 1);
        self.lists.invalidate();
        self.particles.truncate(kept);
        self.history.truncate(kept);
        self.tags.truncate(kept);
    }

    /// The removals of each zone's particles by place: [`ZONE_COUNTED`] places, or none before
    /// the first removal.
    pub fn zone_removals(&self) -> &[ZoneRemovals] {
        &self.zone_removals
    }

    /// Replaces the zones' removal counts (a restored run's; by place, the rest zero).
    pub fn set_zone_removals(&mut self, zones: &[ZoneRemovals]) {
        self.zone_removals = zones[..zones.len().min(ZONE_COUNTED as usize)].to_vec();
    }

    /// Counts a removal for `cause` of the particle tagged `tag`.
    pub(crate) fn count_zone_removal(&mut self, tag: u32, cause: u32) {
        if self.zone_removals.is_empty() {
            self.zone_removals = vec![ZoneRemovals::default(); ZONE_COUNTED as usize];
        }
        self.zone_removals[zone_place(tag)].add(cause);
    }

    pub fn clear(&mut self) {
        self.lists.invalidate();
        self.zone_removals.clear();
        self.particles.clear();
        self.history.clear();
        self.tags.clear();
        self.counters = StepCounters::default();
    }

    /// Hash, stable sort by cell, every cell's first slot and reorder into `sorted` (Eqs. 1–2, §2).
    /// A counting sort, as on the GPU: count each cell's particles, turn the counts into each
    /// cell's end, then place the slots from the last, so each cell keeps its slots in order (a
    /// stable sort by key).
    pub fn build_grid(&mut self) {
        let grid = self.grid.for_slots(self.particles.len() as u32);
        self.sort_grid = grid;
        let dead = grid.dead_key();
        // The buffers are kept from substep to substep: allocating them anew costs page faults
        // for every one of their pages.
        let mut slot_keys = std::mem::take(&mut self.slot_keys);
        slot_keys.clear();
        slot_keys.par_extend(self.particles.par_iter().map(|p| if in_grid(p) { grid.cell_id(grid.cell_coord(p.position())) } else { dead }));
        // One entry per cell and one for the removed (the dead key): counts, then each one's end,
        // then, as the slots are placed, each one's first slot (the removed ones' is the live count).
        self.cell_start.clear();
        self.cell_start.resize(grid.num_cells() as usize + 1, 0);
        let n = slot_keys.len();
        self.keys.clear();
        self.keys.resize(n, 0);
        self.values.clear();
        self.values.resize(n, 0);
        counting_sort(&slot_keys, &mut self.cell_start, &mut self.keys, &mut self.values);
        self.slot_keys = slot_keys;
        let particles = &self.particles;
        self.sorted.clear();
        self.sorted.par_extend(self.values.par_iter().map(|&i| particles[i as usize]));
    }

    /// What the 27-cell gathers under `u` visit in a substep, summed over the live particles,
    /// after [`CpuSim::build_grid`]: candidates (themselves excepted) in the cells within
    /// [`gather_reach`], the candidates that touch (each contact counted from both sides), the
    /// other candidates within the neighbourhood's reach and the cell table entries looked up
    /// (two per row piece); what the step's tiles stage ([`staging`]); and with the granular law
    /// what the contacts' searches of the last history read and the entries the new one fills.
    /// The GPU's gathers visit and read the same.
    pub fn gather_counts(&self, u: &SimUniform) -> GatherCounts {
        let granular = u.contact_model == CONTACT_GRANULAR;
        let tiles = self.sorted.par_chunks(STEP_TILE as usize).enumerate();
        tiles
            .map(|(t, tile)| {
                let mut counts = GatherCounts::default();
                let staging = staging::stage_tile(&self.sort_grid, &self.cell_start, tile, u);
                for (j, p) in tile.iter().enumerate().filter(|(_, p)| in_grid(p)) {
                    let j = t * STEP_TILE as usize + j;
                    let (pa, ra) = (Vec3A::from_vec4(p.pos_radius), p.radius());
                    let mine = self.values[j];
                    let (mut cursor, mut owned) = (0, 0);
                    let wrapped = !rows_contiguous(&self.sort_grid, self.sort_grid.cell_coord(p.position()));
                    for_each_keyed_row_piece(&self.sort_grid, &self.cell_start, p.position(), gather_reach(u, ra), |key, range| {
                        counts.lookups += 2;
                        counts.wrapped_lookups += 2 * wrapped as u64;
                        let staged = staging.stages(key);
                        for k in range.filter(|&k| k != j) {
                            let b = &self.sorted[k];
                            counts.candidates += 1;
                            counts.staged_candidates += staged as u64;
                            counts.near += within_reach(pa, ra, Vec3A::from_vec4(b.pos_radius), b.radius()) as u64;
                            if touching(pa, ra, b).is_none() {
                                continue;
                            }
                            counts.contacts += 1;
                            if granular {
                                let ids = &mut counts.history_ids;
                                let found = search_contact(&self.history, (mine, &mut cursor), self.values[k], || *ids += 1);
                                counts.history_found += found.is_some() as u64;
                                owned += (j < k) as u64;
                            }
                        }
                    });
                    counts.history_kept += owned.min(CONTACT_SLOTS as u64);
                }
                counts.staged_slots = staging.slots as u64;
                counts
            })
            .reduce(GatherCounts::default, |a, b| GatherCounts {
                candidates: a.candidates + b.candidates,
                contacts: a.contacts + b.contacts,
                near: a.near + b.near,
                lookups: a.lookups + b.lookups,
                wrapped_lookups: a.wrapped_lookups + b.wrapped_lookups,
                staged_candidates: a.staged_candidates + b.staged_candidates,
                staged_slots: a.staged_slots + b.staged_slots,
                history_ids: a.history_ids + b.history_ids,
                history_found: a.history_found + b.history_found,
                history_kept: a.history_kept + b.history_kept,
            })
    }

    /// Σ over live particles of the live particles in its cell, itself included (Σ m² over cells),
    /// after [`CpuSim::build_grid`].
    pub fn cell_mates(&self) -> u64 {
        self.cell_start.windows(2).map(|w| (w[1] - w[0]) as u64).map(|m| m * m).sum()
    }

    /// Calls `visit` with the sorted slot of every candidate neighbour of the particle at sorted
    /// slot `j` and `pa` (itself excepted), in the order of the gathers in forces.wgsl: from its
    /// neighbour list where one is kept (the candidates that can act, [`lists`]), else over those
    /// of the 27 surrounding cells within `reach` m.
    #[inline]
    fn for_each_candidate(&self, j: usize, pa: Vec3, reach: f32, mut visit: impl FnMut(usize)) {
        if let Some(entries) = self.lists_in_order(j) {
            entries.iter().for_each(|&e| visit(self.lists.partner_slot(e)));
            return;
        }
        for_each_row_piece(&self.sort_grid, &self.cell_start, pa, reach, |range| range.filter(|&k| k != j).for_each(&mut visit));
    }

    /// The entries of the list of the particle at sorted slot `j` in the gather's order, where
    /// lists are kept and its list is not too long.
    #[inline]
    fn lists_in_order(&self, j: usize) -> Option<&[u32]> {
        self.lists.valid().then(|| self.lists.entries_in_order(j)).flatten()
    }

    /// Sum of contact forces on the particle at sorted slot `j` from the others, as on the GPU.
    /// With the granular law, also the torque, what resists rolling and the new contact history (its spin is set by the step; its `rest` holds the least rest time of a
    /// neighbour within [`NEIGHBOUR_REACH`] in the last substep, `f32::MAX` for none, until the step
    /// sets it). Last, for the depth-averaged laws, the mean velocity of the particle and its
    /// neighbours within [`NEIGHBOUR_REACH`] in the last substep (else its own).
    fn gather_force(&self, u: &SimUniform, j: usize, p: &Particle, next: &mut ParticleHistory) -> (Vec3, Vec3A, RollingSums, Vec3) {
        let (pa, va, ra) = (Vec3A::from_vec4(p.pos_radius), Vec3A::from_vec4(p.vel_inv_mass), p.radius());
        let averaged = depth_averaged(u);
        let reach = gather_reach(u, ra);
        let mut flow = (Vec3A::ZERO, 0.0f32);
        let mut add_flow = |b: &Particle| {
            if averaged && within_reach(pa, ra, Vec3A::from_vec4(b.pos_radius), b.radius()) {
                flow.0 += Vec3A::from_vec4(b.vel_inv_mass);
                flow.1 += 1.0;
            }
        };
        let mut force = Vec3A::ZERO;
        let mut torque = Vec3A::ZERO;
        let mut rolling = RollingSums::default();
        if u.contact_model == CONTACT_GRANULAR {
            *next = ParticleHistory { rest: f32::MAX, ..ParticleHistory::default() };
            let before = self.values[j];
            let wa = Vec3A::from_array(self.history[before as usize].spin);
            let mut meeting = Meeting { sim: self, j, ra, clocks: reads_neighbourhood(u), averaged, next, kept: 0, sums: GatherSums::default() };
            if let Some(entries) = self.pairs_evaluated.then(|| self.lists_in_order(j)).flatten() {
                for &e in entries {
                    let (near, contact) = self.lists.granular_contact(&self.pair_contacts, e);
                    meeting.meet(self.lists.partner_slot(e), near, contact);
                }
            } else {
                let mut cursor = 0;
                self.for_each_candidate(j, p.position(), reach, |k| {
                    let b = &self.sorted[k];
                    let xi_old = || remembered(&self.history, (before, &mut cursor), self.values[k]);
                    let wb = Vec3A::from_vec4(self.spin_rest[k]);
                    let contact = granular_force(u, pa, va, wa, ra, p.vel_inv_mass.w, b, wb, xi_old);
                    let rb = b.radius();
                    let near = within_reach(pa, ra, Vec3A::from_vec4(b.pos_radius), rb);
                    meeting.meet(k, near, contact.map(|c| (c, rolling_budget(u, c.normal, ra, rb))));
                });
            }
            (force, torque, rolling, flow) = (meeting.sums.force, meeting.sums.torque, meeting.sums.rolling, meeting.sums.flow);
        } else if let Some(entries) = self.pairs_evaluated.then(|| self.lists_in_order(j)).flatten() {
            for &e in entries {
                force += self.lists.pair_force(&self.pair_forces, e);
            }
            if averaged {
                entries.iter().for_each(|&e| add_flow(&self.sorted[self.lists.partner_slot(e)]));
            }
        } else {
            self.for_each_candidate(j, p.position(), reach, |k| {
                force += contact_force(u, pa, va, ra, &self.sorted[k]);
                add_flow(&self.sorted[k]);
            });
        }
        // The particle counts itself, after its neighbours.
        let mean = if averaged { (va + flow.0) / (1.0 + flow.1) } else { va };
        (force.into(), torque, rolling, mean.into())
    }

    /// The particle at sorted slot `j` after this substep, counting removals in `counts`; its
    /// new history into `history` (left as it is where the law keeps none; written in place, as
    /// 128 bytes are too many to pass back). `cache` keeps the task's planes of `planes`.
    fn step_particle(
        &self,
        u: &SimUniform,
        (planes, cache): (&TerrainPlanes, &mut PlaneCache),
        j: usize,
        (sums, counts): (&ImpulseSums, &RemovalCounts),
        history: &mut ParticleHistory,
    ) -> Particle {
        let p = self.sorted[j];
        let (r, inv_mass) = (p.radius(), p.vel_inv_mass.w);
        let removed = |c: Vec3, v: Vec3| Particle { pos_radius: c.extend(-r), vel_inv_mass: v.extend(inv_mass) };
        if !p.is_alive() {
            *history = ParticleHistory::default();
            return p;
        }
        let tag = || self.tags.get(self.values[j] as usize).copied().unwrap_or(0);
        if !in_grid(&p) {
            counts.remove(tag(), REMOVAL_NON_FINITE);
            *history = ParticleHistory::default();
            return removed(Vec3::ZERO, Vec3::ZERO);
        }
        let (force, torque, mut rolling, flow) = self.gather_force(u, j, &p, history);
        let mut v = p.velocity() + (force * inv_mass + u.gravity) * u.dt;
        let here_triangle = planes.triangle_at(p.position().x, p.position().z);
        let here = here_triangle.and_then(|t| cache.triangle_plane(planes, t));
        if let Some(here) = here {
            v = terrain_velocity(u, here, (&self.depth, &self.resistance), p.position(), v, (p.velocity(), flow), r);
        }
        if u.contact_model == CONTACT_GRANULAR {
            if let Some(here) = here {
                rolling.add_ground(u, ground_support(u, here, p.position(), r, inv_mass), r);
            }
            let before = &self.history[self.values[j] as usize];
            history.spin = spin_response(u, Vec3A::from_array(before.spin), torque, &rolling, inv_mass, r).to_array();
        }
        // Without bodies, not even the calls: with none to visit they took 6 % of a substep.
        let bodies = !self.bodies.is_empty();
        if bodies {
            v = bodies_velocity(&self.bodies, sums, u.dt, p.position(), v, r, inv_mass);
        }
        let c = p.position() + v * u.dt;
        if !(c.is_finite() && v.is_finite()) {
            counts.remove(tag(), REMOVAL_NON_FINITE);
            return removed(Vec3::ZERO, Vec3::ZERO);
        }
        // Most substeps end over the triangle they began over: its plane is already known.
        let there_triangle = planes.triangle_at(c.x, c.z);
        let there = if there_triangle == here_triangle { here } else { there_triangle.and_then(|t| cache.triangle_plane(planes, t)) };
        let Some(there) = there else {
            counts.remove(tag(), REMOVAL_OUTSIDE);
            return removed(c, v);
        };
        let c = terrain_project(there, c, r);
        let c = if bodies { bodies_project(&self.bodies, c, r) } else { c };
        if u.contact_model == CONTACT_GRANULAR {
            history.rest = rest_time(u, held_rest(u, self.history[self.values[j] as usize].rest, history.rest), v);
        }
        Particle { pos_radius: c.extend(r), vel_inv_mass: v.extend(inv_mass) }
    }

    /// One substep on `planes` raised by the deposit (`u.num_particles` is ignored: every stored
    /// particle is stepped).
    pub fn step(&mut self, u: &SimUniform, planes: &TerrainPlanes) {
        let surface = self.deposit.surface().filter(|s| s.generation == planes.generation).cloned();
        let planes = surface.as_ref().unwrap_or(planes);
        if u.contact_model != self.contact_model {
            // Another law's entries (or none) are no history for this one.
            self.contact_model = u.contact_model;
            self.history.fill(ParticleHistory::default());
        }
        self.history.resize(self.particles.len(), ParticleHistory::default());
        if depth_averaged(u) {
            build_depth(u, &self.particles, &mut self.depth);
        }
        self.build_grid();
        self.lists.follow(&self.values);
        let reach = if reads_neighbourhood(u) { NEIGHBOUR_REACH.max(1.0) } else { 1.0 };
        if self.lists.enabled && !self.lists.hold(&self.sorted, reach) {
            let mut lists = std::mem::take(&mut self.lists);
            lists.build(&self.sort_grid, &self.cell_start, &self.sorted, reach);
            self.lists = lists;
        }
        self.lists.refresh_order(&self.sort_grid, &self.keys);
        if u.contact_model == CONTACT_GRANULAR {
            let history = &self.history;
            self.spin_rest.clear();
            self.spin_rest.par_extend(self.values.par_iter().map(|&i| {
                let h = &history[i as usize];
                Vec4::new(h.spin[0], h.spin[1], h.spin[2], h.rest)
            }));
        }
        // Each pair once (its contact history is the pair's too, see `ContactSlot`).
        self.pairs_evaluated = self.lists.pairs_usable();
        if self.pairs_evaluated && u.contact_model == CONTACT_GRANULAR {
            self.lists.granular_pairs(u, (&self.sorted, &self.spin_rest), &self.values, &self.history, &mut self.pair_contacts);
        } else if self.pairs_evaluated {
            self.lists.pair_forces(u, &self.sorted, &mut self.pair_forces);
        }
        let counts = RemovalCounts::default();
        let sums = ImpulseSums::new(self.bodies.bodies.len());
        let (mut next, mut next_history, mut next_tags) = std::mem::take(&mut self.spare);
        let n = self.sorted.len();
        next.resize(n, Particle::default());
        let this = &*self;
        if u.contact_model == CONTACT_GRANULAR {
            next_history.resize(n, ParticleHistory::default());
            next.par_iter_mut().zip(next_history.par_iter_mut()).enumerate().for_each_init(
                || PlaneCache::new(planes),
                |cache, (j, (p, h))| {
                    *p = this.step_particle(u, (planes, cache), j, (&sums, &counts), h);
                },
            );
            std::mem::swap(&mut self.history, &mut next_history);
        } else {
            next.par_iter_mut().enumerate().for_each_init(
                || (ParticleHistory::default(), PlaneCache::new(planes)),
                |(none, cache), (j, p)| *p = this.step_particle(u, (planes, cache), j, (&sums, &counts), none),
            );
        }
        std::mem::swap(&mut self.particles, &mut next);
        self.tags.resize(n, 0);
        next_tags.clear();
        next_tags.extend(self.values.iter().map(|&i| self.tags[i as usize]));
        std::mem::swap(&mut self.tags, &mut next_tags);
        self.spare = (next, next_history, next_tags);
        let removals = counts.removals.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
        if !removals.is_empty() {
            // A list must not name a removed particle.
            self.lists.invalidate();
        }
        for (tag, cause) in removals {
            if cause == REMOVAL_OUTSIDE {
                self.counters.removed_outside += 1;
            } else {
                self.counters.removed_non_finite += 1;
            }
            self.count_zone_removal(tag, cause);
        }
        BodyImpulse::accumulate(&mut self.impulses, &sums.take());
    }

    /// The impulse sums since the last call, zeroed (what the GPU path reads back).
    pub fn take_impulses(&mut self) -> Vec<BodyImpulse> {
        std::mem::take(&mut self.impulses)
    }
}

/// The stable counting sort of `slot_keys` (each < `starts.len()`): `keys` and `values` get the
/// keys in order and each one's slot, `starts[c]` the first place of key c (all of `starts`
/// zero before; `keys` and `values` as long as `slot_keys`). In parallel by key range: each
/// task counts, sums and places the keys of its range, which fill one stretch of the output,
/// scanning all of `slot_keys` (cheap, in order); the ranges split the slots about evenly, as
/// the keys are nearly in order (those of the last substep's order).
fn counting_sort(slot_keys: &[u32], starts: &mut [u32], keys: &mut [u32], values: &mut [u32]) {
    let (n, cells) = (slot_keys.len(), starts.len() as u32);
    let tasks = rayon::current_num_threads().clamp(1, 64);
    let mut bounds: Vec<u32> = (0..tasks).map(|t| if t == 0 { 0 } else { slot_keys.get(t * n / tasks).map_or(cells, |&k| k.min(cells)) }).collect();
    bounds.push(cells);
    for t in 1..bounds.len() {
        bounds[t] = bounds[t].max(bounds[t - 1]);
    }
    // Counts, then each key's end within its range; a range's total.
    let mut ranges: Vec<(u32, &mut [u32])> = Vec::with_capacity(tasks);
    let mut rest = starts;
    for w in bounds.windows(2) {
        let (range, tail) = rest.split_at_mut((w[1] - w[0]) as usize);
        ranges.push((w[0], range));
        rest = tail;
    }
    let totals: Vec<u32> = ranges
        .par_iter_mut()
        .map(|(first, range)| {
            let (first, len) = (*first, range.len() as u32);
            for &k in slot_keys {
                if k.wrapping_sub(first) < len {
                    range[(k - first) as usize] += 1;
                }
            }
            let mut end = 0;
            for s in range.iter_mut() {
                end += *s;
                *s = end;
            }
            end
        })
        .collect();
    // Each range's stretch of the output; the slots placed from the last, so the sort is stable.
    let mut stretches = Vec::with_capacity(tasks);
    let (mut keys, mut values, mut offset) = (keys, values, 0u32);
    for ((first, range), &total) in ranges.into_iter().zip(&totals) {
        let (k, kt) = keys.split_at_mut(total as usize);
        let (v, vt) = values.split_at_mut(total as usize);
        stretches.push((first, range, k, v, offset));
        (keys, values, offset) = (kt, vt, offset + total);
    }
    stretches.into_par_iter().for_each(|(first, range, keys, values, offset)| {
        let len = range.len() as u32;
        for (i, &k) in slot_keys.iter().enumerate().rev() {
            if k.wrapping_sub(first) < len {
                let start = &mut range[(k - first) as usize];
                *start -= 1;
                keys[*start as usize] = k;
                values[*start as usize] = i as u32;
            }
        }
        range.iter_mut().for_each(|s| *s += offset);
    });
}

/// What a granular gather sums over a particle's contacts.
#[derive(Default)]
struct GatherSums {
    force: Vec3A,
    torque: Vec3A,
    rolling: RollingSums,
    /// Σ of the velocities of the neighbours within [`NEIGHBOUR_REACH`], and their count (for the
    /// depth-averaged laws).
    flow: (Vec3A, f32),
}

/// One granular gather of the particle at sorted slot `j` (of radius `ra`): what each candidate
/// it meets adds. A method the compiler inlines into both of the gather's loops
/// (a closure shared by the two was called, not inlined: 53 instructions a call).
struct Meeting<'a> {
    sim: &'a CpuSim,
    j: usize,
    ra: f32,
    /// Whether the rest clocks read the neighbours (`reads_neighbourhood`).
    clocks: bool,
    /// Whether the law is depth-averaged (it takes the flow's mean velocity).
    averaged: bool,
    /// The new history: its rest clock, and the contacts the particle owns.
    next: &'a mut ParticleHistory,
    kept: usize,
    sums: GatherSums,
}

impl Meeting<'_> {
    /// What the candidate at sorted slot `k` adds: `near` whether it lies within
    /// [`NEIGHBOUR_REACH`] ([`within_reach`]), and where they touch their contact with its
    /// [`rolling_budget`].
    #[inline(always)]
    fn meet(&mut self, k: usize, near: bool, contact: Option<(GranularContact, f32)>) {
        let spin_rest = self.sim.spin_rest[k];
        if self.clocks && near {
            self.next.rest = self.next.rest.min(spin_rest.w);
        }
        if self.averaged && near {
            self.sums.flow.0 += Vec3A::from_vec4(self.sim.sorted[k].vel_inv_mass);
            self.sums.flow.1 += 1.0;
        }
        let Some((c, budget)) = contact else { return };
        self.sums.force += c.force;
        self.sums.torque += c.torque(self.ra);
        self.sums.rolling.add_contact(budget, c.normal, Vec3A::from_vec4(spin_rest));
        // The lower slot owns the contact; ξ's zeros are stored as +0, so that a mirrored
        // contact leaves the bits of the partner's own evaluation.
        if self.j < k && self.kept < CONTACT_SLOTS {
            self.next.contacts[self.kept] = ContactSlot { partner: k as u32 + 1, xi: (c.xi + Vec3A::ZERO).to_array() };
            self.kept += 1;
        }
    }
}

/// The particles a substep removed: each one's tag and cause. Removals are rare, so a list.
#[derive(Default)]
struct RemovalCounts {
    removals: std::sync::Mutex<Vec<(u32, u32)>>,
}

impl RemovalCounts {
    fn remove(&self, tag: u32, cause: u32) {
        self.removals.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push((tag, cause));
    }
}
