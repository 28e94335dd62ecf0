//! The configured grid grows with the capacity: a release wider than `SimConfig::grid_dims` does
//! not fold onto itself, and while few slots are in use the sort wraps to the same grids as a
//! grid that never grew.

use bevy::math::{UVec3, Vec3};
use bevy_avalanche::params::ActiveParams;
use bevy_avalanche::sim::SimConfig;
use bevy_avalanche::sim::grid::SimGrid;
use proptest::prelude::*;

use crate::common::{Rng, block, cpu_steps, flat, grid, uniform};

/// A configuration of `dims` and `capacity` whose cells are 1 m, as `common::grid`'s.
fn config(dims: UVec3, capacity: u32) -> SimConfig {
    SimConfig { capacity, grid_dims: dims, max_radius: 0.5, ..Default::default() }
}

fn cells(g: SimGrid) -> u64 {
    g.dims.x as u64 * g.dims.y as u64 * g.dims.z as u64
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

    /// A position's cell is ⌊p / cell⌋ as `f32::floor` and a saturating cast give it, for any
    /// coordinate: fractions either side of zero, −0, integers, values past 2²³ and past
    /// `i32`, infinities and NaN (cell 0).
    #[test]
    fn a_position_s_cell_is_the_floor_of_its_coordinates(
        p in prop::array::uniform3(prop_oneof![
            4 => -40.0f32..40.0,
            1 => prop::num::f32::ANY,
            1 => prop::sample::select(vec![-0.0f32, 0.0, -1.0, 1.0, 8_388_607.5, -8_388_609.0, 3e9, -3e9, f32::INFINITY, f32::NEG_INFINITY, f32::NAN]),
        ]),
        cell_size in prop_oneof![Just(1.0f32), 0.1f32..3.0],
    ) {
        let g = SimGrid { dims: UVec3::new(16, 8, 16), cell_size };
        let expected = p.map(|x| (x / cell_size).floor() as i32);
        prop_assert_eq!(g.cell_coord(Vec3::from_array(p)).to_array(), expected, "{:?} / {}", p, cell_size);
    }

    /// Growth adds x and z cells up to four a slot of the capacity and nothing else; a sort of
    /// no more slots than the configured grid serves wraps to exactly that grid's own grids.
    #[test]
    fn the_grid_grows_in_x_and_z_and_wraps_back_to_the_configured_grids(
        e in (2u32..9, 2u32..7, 2u32..9),
        capacity in 1u32..(1 << 22),
        in_use in 0.0f64..=1.0,
    ) {
        let dims = UVec3::new(1 << e.0, 1 << e.1, 1 << e.2);
        let configured = grid(dims);
        let grown = config(dims, capacity).grid();
        let wanted = (4 * capacity as u64).next_power_of_two();
        prop_assert!(grown.validate().is_ok());
        prop_assert_eq!(grown.cell_size, configured.cell_size);
        prop_assert_eq!(grown.dims.y, dims.y, "never in height");
        prop_assert!(grown.dims.x >= dims.x && grown.dims.z >= dims.z);
        prop_assert_eq!(cells(grown), cells(configured).max(wanted));
        if wanted >= cells(configured) {
            prop_assert_eq!(grown.for_slots(capacity), grown, "a full capacity sorts on the grown grid");
        }
        let slots = (capacity as f64 * in_use) as u32;
        if (4 * slots as u64).next_power_of_two() <= cells(configured) {
            prop_assert_eq!(grown.for_slots(slots), configured.for_slots(slots));
        }
    }

    /// The 27 cells around any cell have 27 distinct ids, all in the grid, and a row's three
    /// cells have consecutive ids wherever its middle cell is not at the wrap in x
    /// (`rows_contiguous`): the skew moves a whole fold, never part of a row.
    #[test]
    fn the_27_cells_around_a_cell_are_distinct_and_rows_consecutive(
        c in prop::array::uniform3(-5_000_000i32..5_000_000),
        dims in prop::array::uniform3(2u32..7),
    ) {
        use bevy::math::IVec3;
        let g = SimGrid { dims: UVec3::from_array(dims.map(|d| 1 << d)), cell_size: 1.0 };
        let c = IVec3::from_array(c);
        let mut ids: Vec<u32> = (0..27).map(|i| g.cell_id(c + IVec3::new(i % 3 - 1, i / 3 % 3 - 1, i / 9 - 1))).collect();
        prop_assert!(ids.iter().all(|&id| id < g.num_cells()));
        if bevy_avalanche::sim::cpu::rows_contiguous(&g, c) {
            for row in ids.chunks(3) {
                prop_assert!(row[1] == row[0] + 1 && row[2] == row[1] + 1, "{:?}", row);
            }
        }
        ids.sort_unstable();
        ids.dedup();
        prop_assert_eq!(ids.len(), 27);
    }
}

/// From a square, x and z double in turn; an invalid configuration is left for the check to name.
#[test]
fn the_default_grid_grows_square_and_a_bad_one_not_at_all() {
    let default = SimConfig::default();
    assert_eq!(default.grid().dims, UVec3::new(128, 32, 256), "{} slots", default.capacity);
    assert_eq!(SimConfig { capacity: 1 << 21, ..default }.grid().dims, UVec3::new(512, 32, 512));
    assert_eq!(SimConfig { capacity: 1 << 17, ..default }.grid().dims, UVec3::new(128, 32, 128), "no growth");
    for dims in [UVec3::new(0, 8, 8), UVec3::new(3, 8, 8), UVec3::new(8, 0, 8)] {
        let g = config(dims, 1 << 20).grid();
        assert_eq!(g.dims, dims);
        assert!(g.validate().is_err(), "{dims}");
    }
}

/// A bed of 900 particles, 15 m × 30 m in two layers, in a configured 8 × 8 × 8 grid (an 8 m
/// period): the grown grid (16 × 8 × 32) holds it without folding, so 60 substeps on it are bit
/// for bit those on a grid far larger than the bed, visiting the same candidates, where the
/// configured grid folds eight copies of the bed's footprint onto each column of cells.
#[test]
fn a_release_wider_than_the_configured_grid_does_not_fold_onto_itself() {
    let mut rng = Rng(11);
    let bed = block(Vec3::splat(0.5), 15, 2, 30, &mut rng);
    let n = bed.len() as u32;
    let grown = config(UVec3::splat(8), n).grid();
    assert_eq!(grown.dims, UVec3::new(16, 8, 32));
    let planes = flat(64);
    let active = ActiveParams::default();
    let run = |g: SimGrid| cpu_steps(g, &planes, &uniform(&active, &g, &planes, n), &bed, 60);
    let (on_grown, on_wide, on_folded) = (run(grown), run(grid(UVec3::new(64, 8, 64))), run(grid(UVec3::splat(8))));
    let bits = |ps: &[bevy_avalanche::sim::layout::Particle]| bytemuck::cast_slice::<_, u32>(ps).to_vec();
    assert_eq!(bits(&on_grown.particles), bits(&on_wide.particles), "the same substeps as on an unwrapped grid");
    let moved = on_grown.particles.iter().zip(&bed).filter(|(p, q)| p.position() != q.position()).count();
    assert_eq!(moved, bed.len(), "every particle moved");
    let u = uniform(&active, &grown, &planes, n);
    let (grown_counts, wide_counts, folded_counts) = (on_grown.gather_counts(&u), on_wide.gather_counts(&u), on_folded.gather_counts(&u));
    assert_eq!(grown_counts, wide_counts);
    assert!(grown_counts.contacts > n as u64, "the layers are in contact: {grown_counts:?}");
    let per = |c: u64| c as f64 / n as f64;
    eprintln!(
        "gather candidates per particle: grown {:.1}, configured {:.1}; contacts {:.1}",
        per(grown_counts.candidates),
        per(folded_counts.candidates),
        per(grown_counts.contacts)
    );
    // About three times as many on the configured 8-cell grid, its folds skewed apart in height.
    assert!(folded_counts.candidates > 2 * grown_counts.candidates, "{folded_counts:?} against {grown_counts:?}");
    // Folding adds candidates, not contacts (the folded run sums in another order, so a few
    // borderline contacts may differ).
    assert!(folded_counts.contacts.abs_diff(grown_counts.contacts) * 100 < grown_counts.contacts, "{folded_counts:?}");
}

/// The gathers skip the cells of the 27 whose nearest point lies beyond a particle's reach, and
/// only those: over 3,000 random particles (radii 0.25–0.5 m, cells of 1 m, lying across the
/// grid's wrap) every pair within the contact's reach, and within the neighbourhood's, is still
/// visited, nothing outside the 27 cells is, and with the contact's reach the gathers visit about
/// a quarter fewer candidates (a point's reach of one cell meets 20.6 of its 27 cells on
/// average: the 7 it shares a face with, an edge cell with probability π/4, a corner cell π/6).
#[test]
fn the_gathers_skip_only_cells_beyond_reach() {
    use bevy::math::{IVec3, Vec3A};
    use bevy_avalanche::compute::constants::NEIGHBOUR_REACH;
    use bevy_avalanche::sim::cpu::{CpuSim, for_each_row_piece};
    use bevy_avalanche::sim::layout::Particle;
    let mut rng = Rng(5);
    let n = 3000;
    let ps: Vec<Particle> =
        (0..n).map(|_| Particle::new(rng.vec3(Vec3::new(-3.0, 0.0, -2.0), Vec3::new(5.0, 8.0, 6.0)), Vec3::ZERO, rng.range(0.25, 0.5), 100.0)).collect();
    let mut cpu = CpuSim::new(grid(UVec3::new(64, 16, 64)), n);
    cpu.append(&ps);
    cpu.build_grid();
    let (g, sorted) = (cpu.sort_grid, cpu.sorted());
    for factor in [1.0, NEIGHBOUR_REACH] {
        let (mut visited_total, mut full_total) = (0usize, 0usize);
        for p in sorted {
            let (pa, ra) = (Vec3A::from_vec4(p.pos_radius), p.radius());
            let mut visited = Vec::new();
            for_each_row_piece(&g, &cpu.cell_start, p.position(), factor * (ra + 0.5 * g.cell_size), |r| visited.extend(r));
            let home = g.cell_coord(p.position());
            let cells: Vec<u32> = (0..27).map(|i| g.cell_id(home + IVec3::new(i % 3 - 1, i / 3 % 3 - 1, i / 9 - 1))).collect();
            let near = |b: &Particle| cells.contains(&g.cell_id(g.cell_coord(b.position())));
            let full: Vec<usize> = (0..sorted.len()).filter(|&k| near(&sorted[k])).collect();
            assert!(visited.iter().all(|k| full.contains(k)), "only candidates of the 27 cells");
            for &k in &full {
                let b = &sorted[k];
                let reach = factor * (ra + b.radius());
                if (pa - Vec3A::from_vec4(b.pos_radius)).length_squared() < reach * reach {
                    assert!(visited.contains(&k), "a partner within reach {reach} m was skipped");
                }
            }
            visited_total += visited.len();
            full_total += full.len();
        }
        let kept = visited_total as f64 / full_total as f64;
        eprintln!("reach factor {factor}: the gathers visit {kept:.3} of the 27 cells' candidates");
        if factor == 1.0 {
            assert!((0.6..0.85).contains(&kept), "{kept}");
        }
    }
}

/// A sheet spread across many folds of the sort grid does not stack them. Under Eq. 1's plain
/// modulo every fold of a sheet on flat ground lands in the same cells, so a particle's 27 cells
/// hold every fold's particles; each fold of x and z lying at its own offset of the wrap in height
/// ([`FOLD_SKEW_X`], [`FOLD_SKEW_Z`]), they hold about what they hold unwrapped. 4,096 particles
/// 1.5 m apart in one layer, a square of 96 m: 6 × 6 folds of the sort grid's 16 × 64 × 16 cells
/// of 1 m. The plain and the unwrapped counts are the test's own, from the particles' cells.
#[test]
fn a_sheet_across_many_folds_does_not_stack_them() {
    use bevy::math::IVec3;
    use bevy_avalanche::sim::cpu::CpuSim;
    use bevy_avalanche::sim::grid::{FOLD_SKEW_X, FOLD_SKEW_Z};
    use bevy_avalanche::sim::layout::Particle;
    use std::collections::HashMap;
    let side = 64;
    let n = side * side;
    let at = |i: u32| Vec3::new((i % side) as f32 * 1.5 + 0.7, 0.5, (i / side) as f32 * 1.5 + 0.7);
    let ps: Vec<Particle> = (0..n).map(|i| Particle::new(at(i), Vec3::ZERO, 0.5, 100.0)).collect();
    let dims = UVec3::new(16, 64, 16);
    let mut cpu = CpuSim::new(grid(dims), n);
    cpu.append(&ps);
    cpu.build_grid();
    assert_eq!(cpu.sort_grid.dims, dims, "four cells a slot");
    let g = cpu.sort_grid;
    // Others in each particle's 27 cells, cells told apart by `key`.
    let others = |key: &dyn Fn(IVec3) -> IVec3| {
        let mut count: HashMap<IVec3, u64> = HashMap::new();
        ps.iter().for_each(|p| *count.entry(key(g.cell_coord(p.position()))).or_default() += 1);
        let around = |home: IVec3| (0..27).map(move |i| home + IVec3::new(i % 3 - 1, i / 3 % 3 - 1, i / 9 - 1));
        let total: u64 = ps.iter().flat_map(|p| around(g.cell_coord(p.position()))).map(|c| count.get(&key(c)).copied().unwrap_or(0)).sum();
        (total - n as u64) as f64 / n as f64
    };
    let unwrapped = others(&|c| c);
    let plain = others(&|c| c & (dims.as_ivec3() - IVec3::ONE));
    let skewed = others(&|c| g.wrapped(c).as_ivec3());
    let u = uniform(&ActiveParams::default(), &g, &flat(16), n);
    let visited = cpu.gather_counts(&u).candidates as f64 / n as f64;
    eprintln!("others in the 27 cells: unwrapped {unwrapped:.2}, plain modulo {plain:.2}, skewed {skewed:.2}; the gathers visit {visited:.2}");
    assert!(plain > 20.0 * unwrapped, "the plain modulo stacks the 36 folds: {plain} against {unwrapped}");
    assert!(skewed < 4.0 * unwrapped, "the skew keeps them apart: {skewed} against {unwrapped}");
    assert!(visited <= skewed, "the gathers visit the 27 cells at most: {visited} against {skewed}");
    // One grid length along x or z is one skew along y.
    let c = IVec3::new(3, 5, 7);
    let shifted = |d: IVec3, y: i32| g.wrapped(c + d) == g.wrapped(c + IVec3::Y * y);
    assert!(shifted(IVec3::X * 16, FOLD_SKEW_X) && shifted(IVec3::Z * 16, FOLD_SKEW_Z) && shifted(IVec3::X * -16, -FOLD_SKEW_X));
}
