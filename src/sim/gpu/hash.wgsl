// Cell hash (Eqs. 1–2) and the count of a counting sort by cell. The cell table holds, per cell,
// the particles hashed to it, then (sim.num_cells + t) the removed particles of tile t (the
// particles i with i / WORKGROUP_SIZE == t), then one zero: an exclusive scan turns it into
// every cell's first sorted slot, the removed ones after every live one, in tile order.
// `hash` reads each particle for its key (and clears the flow depth field around it);
// `count_keys` counts the keys the last step wrote for the particles it moved, which are the
// keys `hash` would compute, when nothing else has written the particles since.

@group(0) @binding(1) var<storage, read> particles: array<Particle>;
// The cell of particle i (slot i in the previous order); num_cells for a removed (or non-finite)
// one (`sort_key`).
@group(0) @binding(2) var<storage, read_write> cell_keys: array<u32>;
// Particle i's arrival rank in its cell: unique, but in no particular order (scatter and
// order_cells in cells.wgsl restore the stable order).
@group(0) @binding(3) var<storage, read_write> ranks: array<u32>;
// The flow depth field (counts of DEPTH_QUANTUM per terrain cell), built only for the
// depth-averaged laws: zeroed here around every particle, summed in cells.wgsl, read by the step.
// Cells no particle is near keep stale counts that nothing reads.
@group(0) @binding(4) var<storage, read_write> depth: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> cell_counts: array<atomic<u32>>;

// Entries of the cell table: the cells, a removed count per tile, and the total.
fn table_len() -> u32 {
    return sim.num_cells + (sim.num_particles + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE + 1u;
}

@compute @workgroup_size(256)
fn clear_cells(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let e = thread_index(wg, num_wg, lid);
    if e < table_len() {
        atomicStore(&cell_counts[e], 0u);
    }
}

@compute @workgroup_size(256)
fn hash(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i >= sim.num_particles {
        return;
    }
    let p = particles[i];
    let key = sort_key(p);
    cell_keys[i] = key;
    count(i, key);
    if key < sim.num_cells && depth_averaged() {
        let c = depth_cell(p.pos_radius.xz);
        for (var dz = -1; dz <= 1; dz++) {
            for (var dx = -1; dx <= 1; dx++) {
                let k = depth_index(c + vec2<i32>(dx, dz));
                if c.x >= 0 && k >= 0 {
                    atomicStore(&depth[k], 0u);
                }
            }
        }
    }
}

@compute @workgroup_size(256)
fn count_keys(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i < sim.num_particles {
        count(i, cell_keys[i]);
    }
}

// Counts particle i under `key`: a live one gets its arrival rank in its cell, a removed one
// adds to its tile's count.
fn count(i: u32, key: u32) {
    if key < sim.num_cells {
        ranks[i] = atomicAdd(&cell_counts[key], 1u);
    } else {
        atomicAdd(&cell_counts[sim.num_cells + i / WORKGROUP_SIZE], 1u);
    }
}
