//! The GPU's counting sort by cell (hash, scan, scatter, stable order, reorder) equals the CPU
//! oracle's stable sort exactly.

use bevy::math::{UVec3, Vec3};
use bevy_avalanche::sim::layout::Particle;

use crate::common::{Rng, cpu_grid, gpu_grid, grid, particle};

fn random_particles(n: usize, lo: Vec3, hi: Vec3, seed: u64) -> Vec<Particle> {
    let mut rng = Rng(seed);
    (0..n).map(|_| particle(rng.vec3(lo, hi), Vec3::ZERO)).collect()
}

fn assert_same(particles: &[Particle], dims: UVec3, max_groups: u32) {
    let g = grid(dims);
    let expected = cpu_grid(g, particles);
    let got = gpu_grid(g, particles, max_groups);
    assert_eq!(got.keys, expected.keys, "sorted keys");
    assert_eq!(got.values, expected.values, "sorted values (stability)");
    assert_eq!(got.cell_start, expected.cell_start, "cell start");
    let bits = |ps: &[Particle]| bytemuck::cast_slice::<Particle, u32>(ps).to_vec();
    assert_eq!(bits(&got.sorted), bits(&expected.sorted), "the reorder (bit for bit: a NaN particle too)");
    // Independent of the oracle: keys ascend, values are a permutation, and every cell's range
    // holds exactly the particles of that cell.
    assert!(got.keys.windows(2).all(|w| w[0] <= w[1]));
    let mut seen = got.values.clone();
    seen.sort_unstable();
    assert!(seen.iter().copied().eq(0..particles.len() as u32), "a permutation");
    for (c, w) in got.cell_start.windows(2).enumerate() {
        assert!(got.keys[w[0] as usize..w[1] as usize].iter().all(|&k| k == c as u32), "cell {c}");
    }
}

#[test]
fn random_sets_of_awkward_sizes() {
    for (n, seed) in [(1, 1), (255, 2), (256, 3), (1000, 4), (3001, 5), (20_000, 6)] {
        let ps = random_particles(n, Vec3::ZERO, Vec3::new(16.0, 8.0, 16.0), seed);
        assert_same(&ps, UVec3::new(16, 8, 16), u32::MAX);
    }
}

#[test]
fn sparse_set_leaves_most_cells_empty() {
    let ps = random_particles(50, Vec3::ZERO, Vec3::splat(64.0), 7);
    let g = grid(UVec3::splat(64));
    let arrays = gpu_grid(g, &ps, u32::MAX);
    let occupied = arrays.cell_start.windows(2).filter(|w| w[1] > w[0]).count();
    assert!(occupied <= 50 && occupied > 40, "{occupied} occupied cells");
    assert_same(&ps, UVec3::splat(64), u32::MAX);
}

#[test]
fn one_huge_cell_keeps_index_order() {
    let ps = random_particles(5000, Vec3::splat(2.1), Vec3::splat(2.9), 8);
    let g = grid(UVec3::splat(8));
    let arrays = gpu_grid(g, &ps, u32::MAX);
    assert!(arrays.keys.iter().all(|&k| k == arrays.keys[0]));
    assert_eq!(arrays.values, (0..5000).collect::<Vec<u32>>(), "a stable sort keeps index order");
    let c = arrays.keys[0] as usize;
    assert_eq!((arrays.cell_start[c], arrays.cell_start[c + 1]), (0, 5000));
    assert_same(&ps, UVec3::splat(8), u32::MAX);
}

#[test]
fn wrapped_coordinates_alias_into_the_grid() {
    // Far outside the 8 × 8 × 8 grid's extent, negative too: Eq. 1 wraps them.
    let ps = random_particles(4000, Vec3::splat(-100.0), Vec3::splat(100.0), 9);
    assert_same(&ps, UVec3::splat(8), u32::MAX);
    // One fold of the sort grid (the 8³ grid wrapped to four cells a slot) further in x and ten
    // in z is that fold's skew further in y (less four wraps in y); one fold further in x alone
    // is another cell.
    use bevy_avalanche::sim::grid::{FOLD_SKEW_X, FOLD_SKEW_Z};
    let d = grid(UVec3::splat(8)).for_slots(3).dims.as_vec3();
    let a = particle(Vec3::new(1.5, 0.5, 0.5), Vec3::ZERO);
    let b = particle(a.position() + Vec3::new(d.x, -4.0 * d.y - (FOLD_SKEW_X + 10 * FOLD_SKEW_Z) as f32, 10.0 * d.z), Vec3::ZERO);
    let c = particle(a.position() + Vec3::new(d.x, 0.0, 0.0), Vec3::ZERO);
    let arrays = gpu_grid(grid(UVec3::splat(8)), &[a, b, c], u32::MAX);
    let key = |i: u32| arrays.keys[arrays.values.iter().position(|&v| v == i).unwrap()];
    assert_eq!(key(0), key(1), "positions whole folds apart, less their skew, share a cell");
    assert_ne!(key(0), key(2), "a fold further in x lies higher in the wrap");
}

#[test]
fn removed_particles_sort_last() {
    let mut ps = random_particles(600, Vec3::ZERO, Vec3::splat(8.0), 10);
    for p in ps.iter_mut().step_by(3) {
        p.pos_radius.w = -0.5;
    }
    ps[1].pos_radius.x = f32::NAN;
    let g = grid(UVec3::splat(8));
    let arrays = gpu_grid(g, &ps, u32::MAX);
    let dead = arrays.keys.iter().filter(|&&k| k == g.dead_key()).count();
    assert_eq!(dead, 201, "200 removed + 1 NaN particle");
    assert!(arrays.keys[600 - dead..].iter().all(|&k| k == g.dead_key()));
    assert_eq!(arrays.cell_start[g.num_cells() as usize], 600 - dead as u32, "the live count");
    assert_same(&ps, UVec3::splat(8), u32::MAX);
    // Removed particles in several tiles (of 256 slots) keep their slot order behind the live ones.
    let mut ps = random_particles(2000, Vec3::ZERO, Vec3::splat(8.0), 14);
    for i in [3, 255, 256, 700, 701, 1999] {
        ps[i].pos_radius.w = -0.5;
    }
    assert_eq!(gpu_grid(g, &ps, u32::MAX).values[1994..], [3, 255, 256, 700, 701, 1999]);
    assert_same(&ps, UVec3::splat(8), u32::MAX);
}

#[test]
fn dispatches_fold_into_two_dimensions() {
    // A limit of 3 workgroups per dimension forces every pass through the 2-D fold.
    let ps = random_particles(2000, Vec3::ZERO, Vec3::splat(16.0), 11);
    assert_same(&ps, UVec3::splat(16), 3);
}

/// A second sort, after the particles moved into a few cells, leaves every emptied cell empty
/// (the table is rebuilt each substep, with no stale ranges).
#[test]
fn cells_emptied_since_the_last_sort_are_empty() {
    use crate::common::{flat, gpu, gpu_grid_arrays, uniform};
    use bevy_avalanche::params::ActiveParams;
    use bevy_avalanche::sim::gpu::GpuSim;
    let g = gpu();
    let grid = grid(UVec3::splat(8));
    let mut sim = GpuSim::new(&g.device, grid, 3000).unwrap();
    let first = random_particles(3000, Vec3::ZERO, Vec3::splat(8.0), 12);
    let second = random_particles(3000, Vec3::splat(1.0), Vec3::splat(3.0), 13);
    for set in [&first, &second] {
        sim.write_particles(&g.queue, 0, set);
        sim.write_uniform(&g.device, &g.queue, &uniform(&ActiveParams::default(), &grid, &flat(4), 3000), 3000).unwrap();
        let mut encoder = g.device.create_command_encoder(&Default::default());
        sim.encode_grid(&mut encoder.begin_compute_pass(&Default::default()));
        g.queue.submit([encoder.finish()]);
    }
    let got = gpu_grid_arrays(&sim);
    assert_eq!(got, cpu_grid(grid, &second));
    assert!(got.cell_start.windows(2).filter(|w| w[1] > w[0]).count() <= 27, "only the 3 × 3 × 3 cells the second set fills");
}

/// The gather's work, counted by the oracle: in a 6 × 6 × 6 block with one particle per cell,
/// each particle visits the occupied cells of its 3 × 3 × 3 neighbourhood (per axis 2 at the
/// faces and 3 inside: 16 per axis, 16³ in all) but not itself, and 216 cells are occupied. Spaced 1.002 m
/// apart, no two touch; pressed to 0.99 m, each touches its face neighbours (6·6·5 pairs per
/// axis, each counted from both sides).
#[test]
fn the_oracle_counts_the_gathers_candidates() {
    use crate::common::{flat, uniform};
    use bevy_avalanche::params::ActiveParams;
    use bevy_avalanche::sim::cpu::{CpuSim, GatherCounts};
    let u = uniform(&ActiveParams::default(), &grid(UVec3::splat(8)), &flat(4), 216);
    let lattice = |spacing: f32| -> Vec<Particle> {
        (0..216u32).map(|i| particle(Vec3::splat(1.5) + Vec3::new((i % 6) as f32, (i / 6 % 6) as f32, (i / 36) as f32) * spacing, Vec3::ZERO)).collect()
    };
    let mut cpu = CpuSim::new(grid(UVec3::splat(8)), 216);
    cpu.append(&lattice(1.002));
    cpu.build_grid();
    assert_eq!(cpu.cell_mates(), 216, "one particle in each occupied cell");
    // 9 rows of 2 lookups each: the grid (8³, within the sort's four cells a slot) wraps
    // nowhere near the lattice, so no row splits.
    assert_eq!(cpu.sort_grid, cpu.grid);
    // Within 1.25·(r_a + r_b) = 1.25 m lie the face neighbours alone (edge ones are 1.40–1.42 m
    // away).
    let visits = |c: GatherCounts| (c.candidates, c.contacts, c.near, c.lookups);
    let rows = (16u64.pow(3) - 216, 0, 2 * 3 * 6 * 6 * 5, 216 * 9 * 2);
    assert_eq!(visits(cpu.gather_counts(&u)), rows);
    cpu.clear();
    cpu.append(&lattice(0.99));
    cpu.build_grid();
    assert_eq!(visits(cpu.gather_counts(&u)), (rows.0, 2 * 3 * 6 * 6 * 5, rows.2, rows.3));
}

/// What the granular law's contacts read of the last history, counted by the oracle: four
/// particles pressed into a square, slots 0 1 (the lower row) and 2 3, touch along its sides (the
/// diagonals lie 1.40 m apart). With no history each of the 8 contact sides reads one id, an
/// empty one, and finds nothing. After a substep the owners' entries in gather order are
/// 0: [1, 2], 1: [3], 2: [3]: 0 finds 1 and 2 at its cursor (one id each), 1 finds its contact
/// with 0 first in 0's entries and its own with 3, 2 finds its contact with 0 second in 0's
/// (two ids) and its own, 3 finds each of its first in 1's and 2's: 9 ids, 8 found. Either way
/// the new history fills 4 entries.
///
/// A particle with more contacts than it keeps: one in a cell with 8 small ones after it at its
/// cell's diagonals, which touch it and not each other, owns all 8 and keeps the first 7. With no
/// history each of the 16 sides reads one id. After a substep, its partner of entry e reads e + 1
/// ids from the front and the eighth all 7 (35), it reads each kept entry once at its cursor and
/// all 7 for the eighth (14), and every kept contact is found from both sides.
#[test]
fn the_oracle_counts_the_history_searches() {
    use crate::common::{flat, uniform};
    use bevy_avalanche::params::{ActiveParams, SimSettings, SnowPreset};
    use bevy_avalanche::sim::cpu::CpuSim;
    let dry = SnowPreset::DRY_ICY;
    let active = ActiveParams::try_new(dry.dem, dry.terrain, SimSettings::default(), 157.0).unwrap();
    let (g, ground) = (grid(UVec3::splat(8)), flat(8));
    let u = uniform(&active, &g, &ground, 4);
    let square: Vec<Particle> =
        [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)].map(|(x, y)| particle(Vec3::new(1.5 + 0.99 * x, 1.5 + 0.99 * y, 1.5), Vec3::ZERO)).to_vec();
    let mut cpu = CpuSim::new(g, 4);
    cpu.append(&square);
    cpu.build_grid();
    let searches = |cpu: &CpuSim| {
        let c = cpu.gather_counts(&u);
        (c.contacts, c.history_ids, c.history_found, c.history_kept)
    };
    assert_eq!(searches(&cpu), (8, 8, 0, 4), "an empty history");
    cpu.step(&u, &ground);
    cpu.build_grid();
    assert_eq!(cpu.values, [0, 1, 2, 3], "the same order");
    assert_eq!(cpu.history.iter().map(|h| h.contacts.iter().filter(|e| e.partner != 0).count()).collect::<Vec<_>>(), [2, 1, 1, 0], "the entries kept");
    assert_eq!(searches(&cpu), (8, 9, 8, 4), "the history of a substep");

    let centre = Vec3::new(1.5, 1.5, 1.5);
    let mut crowd = vec![particle(centre, Vec3::ZERO)];
    crowd.extend(
        (0..8)
            .map(|i| Vec3::new((i & 1) as f32, (i >> 1 & 1) as f32, (i >> 2) as f32) * 2.0 - 1.0)
            .map(|d| Particle::new(centre + 0.398 * d, Vec3::ZERO, 0.2, 10.0)),
    );
    let mut cpu = CpuSim::new(g, 9);
    cpu.append(&crowd);
    cpu.build_grid();
    assert_eq!(searches(&cpu), (16, 16, 0, 7), "an empty history");
    cpu.step(&u, &ground);
    cpu.build_grid();
    assert_eq!(cpu.values, [0, 1, 2, 3, 4, 5, 6, 7, 8], "the same order");
    assert_eq!(cpu.history[0].contacts.iter().filter(|e| e.partner != 0).count(), 7, "the entries kept");
    assert_eq!(searches(&cpu), (16, 49, 14, 7), "the history of a substep");
}

/// What a tile of the step stages, counted by the oracle's twin of the staging: a 3 × 3 × 3 block
/// with one particle per cell is one tile, and every particle of it is a candidate of another, so
/// the tile stages exactly its own 27 slots, and every candidate (per axis 2 cells at the faces
/// and 3 inside: 7³ in all, less the particles themselves) is read there. The same holds with the
/// block across the grid's x wrap, where rows split into cells (and a staging step reads their
/// cell table entries again for the gathers).
#[test]
fn the_oracle_counts_what_a_tile_stages() {
    use crate::common::{flat, uniform};
    use bevy_avalanche::params::ActiveParams;
    use bevy_avalanche::sim::cpu::CpuSim;
    let g = grid(UVec3::splat(8));
    let u = uniform(&ActiveParams::default(), &g, &flat(4), 27);
    // The sort grid of 27 slots is 4 × 8 × 4 cells, so the particles of the sort's cells x = 0
    // and 3 split their rows into cells, all 27 within reach: 27 pieces of 2 lookups each, which a
    // staging step reads twice. The first block has a face of 9 in x = 3, the second two of 9, in
    // x = −1 (3) and 0.
    for (corner, wrapped) in [(Vec3::splat(1.5), 9 * 27 * 2), (Vec3::new(-0.5, 1.5, 1.5), 18 * 27 * 2)] {
        let block: Vec<Particle> =
            (0..27u32).map(|i| particle(corner + Vec3::new((i % 3) as f32, (i / 3 % 3) as f32, (i / 9) as f32) * 1.002, Vec3::ZERO)).collect();
        let mut cpu = CpuSim::new(g, 27);
        cpu.append(&block);
        cpu.build_grid();
        let counts = cpu.gather_counts(&u);
        let sort = cpu.sort_grid.dims;
        assert_eq!(sort, UVec3::new(4, 8, 4));
        assert_eq!(
            (counts.candidates, counts.staged_candidates, counts.staged_slots, counts.wrapped_lookups),
            (7u64.pow(3) - 27, 7u64.pow(3) - 27, 27, wrapped),
            "block at {corner}, sort grid {sort}"
        );
    }
}

/// Where a tile's runs overflow the staged copy, it stages them shortest first while they fit:
/// intervals of four keys (two overlapping) merge into runs of 600, 300 and 100 slots, 1,000 in
/// all against 928; the 100 and the 300 are staged, the 600 is left to storage.
#[test]
fn a_tile_whose_runs_overflow_stages_the_shortest() {
    use bevy_avalanche::compute::constants::{STAGE_KEYS, STAGED_SLOTS};
    use bevy_avalanche::sim::cpu::staging::staged_runs;
    let mut bounds = [(0, 0); STAGE_KEYS as usize];
    bounds[9] = (2000, 2100);
    bounds[3] = (400, 600);
    bounds[17] = (1000, 1300);
    bounds[40] = (0, 500);
    let staging = staged_runs(bounds);
    // The expectations hold for a staged copy of 900 to 999 slots.
    const { assert!(900 <= STAGED_SLOTS && STAGED_SLOTS < 1000) };
    assert_eq!((staging.slots, staging.runs_left), (400, 1));
    let staged: Vec<usize> = (0..STAGE_KEYS as usize).filter(|&k| staging.stages(k)).collect();
    assert_eq!(staged, [9, 17], "the keys of the two shorter runs");
    // Runs that fit are all staged, touching intervals merged into one.
    bounds[40] = (100, 400);
    let staging = staged_runs(bounds);
    assert_eq!((staging.slots, staging.runs_left), (900, 0));
    assert!([3, 9, 17, 40].iter().all(|&k| staging.stages(k)) && !staging.stages(0));
}

/// After substeps the sort counts the keys the step wrote instead of hashing the particles: the
/// grid it builds equals the oracle's from the particles as read back, a few of them removed
/// off the terrain's edge in the meantime.
#[test]
fn the_keys_the_step_writes_sort_as_the_hash_would() {
    use crate::common::{flat, gpu, gpu_grid_arrays, uniform};
    use bevy_avalanche::compute::read_buffer_blocking;
    use bevy_avalanche::params::ActiveParams;
    use bevy_avalanche::sim::gpu::GpuSim;
    let g = gpu();
    let grid = grid(UVec3::new(16, 8, 16));
    let planes = flat(16);
    let mut rng = Rng(15);
    let mut ps: Vec<Particle> =
        (0..3000).map(|_| particle(rng.vec3(Vec3::new(1.0, 0.5, 1.0), Vec3::new(15.0, 6.0, 15.0)), rng.vec3(Vec3::splat(-3.0), Vec3::splat(3.0)))).collect();
    for (i, p) in ps.iter_mut().take(10).enumerate() {
        *p = particle(Vec3::new(15.97, 0.5, 1.5 + i as f32), Vec3::new(30.0, 0.0, 0.0));
    }
    let n = ps.len() as u32;
    let mut sim = GpuSim::new(&g.device, grid, n).unwrap();
    sim.upload_terrain(&g.device, &planes).unwrap();
    sim.write_particles(&g.queue, 0, &ps);
    sim.write_uniform(&g.device, &g.queue, &uniform(&ActiveParams::default(), &grid, &planes, n), n).unwrap();
    let mut encoder = g.device.create_command_encoder(&Default::default());
    sim.encode_substeps(&mut encoder, 4);
    g.queue.submit([encoder.finish()]);
    let moved: Vec<Particle> = bytemuck::pod_collect_to_vec(&read_buffer_blocking(&g.device, &g.queue, &sim.particles, n as u64 * 32).unwrap());
    assert_eq!(moved.iter().filter(|p| !p.is_alive()).count(), 10, "the ten at the edge left the terrain");
    let mut encoder = g.device.create_command_encoder(&Default::default());
    sim.encode_grid(&mut encoder.begin_compute_pass(&Default::default()));
    g.queue.submit([encoder.finish()]);
    let got = gpu_grid_arrays(&sim);
    let expected = cpu_grid(grid, &moved);
    assert_eq!(got.keys, expected.keys, "sorted keys");
    assert_eq!(got.values, expected.values, "sorted values (stability)");
    assert_eq!(got.cell_start, expected.cell_start, "cell start");
    assert!(got.sorted == expected.sorted, "the reorder");
}
