// The counting sort's placement and the reorder. After the scan, cell_start[c] is the first
// sorted slot of cell c and cell_start[c + 1] one past its last, for every cell (so an empty cell
// has an empty range, and cells c..c+2 span cell_start[c]..cell_start[c + 3]). The order is the
// stable one: by cell, then by slot in the previous order, as a stable sort by key gives (and
// the CPU oracle's sort). So the same particles give the same order whatever order the atomics
// of the hash ran in, and runs are bit-reproducible.

@group(0) @binding(1) var<storage, read> cell_keys: array<u32>;
// The hash's arrival ranks, in the buffer that `values` then overwrites.
@group(0) @binding(2) var<storage, read> ranks: array<u32>;
@group(0) @binding(3) var<storage, read> particles: array<Particle>;
@group(0) @binding(4) var<storage, read_write> sorted: array<Particle>;
@group(0) @binding(5) var<storage, read> cell_start: array<u32>;
// The live particles of each cell, in arrival order (scatter), then by previous slot (values);
// the tags' spare order lends its buffer (`SortInputs::scratch` in cells.rs).
@group(0) @binding(6) var<storage, read_write> unordered: array<u32>;
// values[j]: the slot the particle at sorted slot j had in the previous order.
@group(0) @binding(8) var<storage, read_write> values: array<u32>;
// The flow depth field, cleared around every particle by the hash pass.
@group(0) @binding(7) var<storage, read_write> depth: array<atomic<u32>>;

// Which threads of this tile hold a removed particle (their stable place counts those before).
var<workgroup> removed_flags: array<u32, WORKGROUP_SIZE>;

// Each live particle to its cell's range, at its arrival rank.
@compute @workgroup_size(256)
fn scatter(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i >= sim.num_particles {
        return;
    }
    let c = cell_keys[i];
    if c < sim.num_cells {
        unordered[cell_start[c] + ranks[i]] = i;
    }
}

// Each particle to its stable sorted slot j, copied there with values[j] = i, and its volume added
// to the flow depth field. A live particle's rank in its cell is the count of its cell's particles
// from earlier slots (cells hold a few particles); a removed one's is the count of removed ones
// before it in its tile, after the removed ones of earlier tiles.
@compute @workgroup_size(256)
fn order_cells(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let tile = group_index(wg, num_wg);
    let i = tile * WORKGROUP_SIZE + lid;
    let n = sim.num_particles;
    var c = 0u;
    if i < n {
        c = cell_keys[i];
    }
    let removed = u32(i < n && c >= sim.num_cells);
    removed_flags[lid] = removed;
    workgroupBarrier();
    if i >= n {
        return;
    }
    var j: u32;
    if removed == 1u {
        j = cell_start[sim.num_cells + tile];
        for (var k = 0u; k < lid; k++) {
            j += removed_flags[k];
        }
    } else {
        let start = cell_start[c];
        let end = cell_start[c + 1u];
        j = start;
        for (var k = start; k < end; k++) {
            j += u32(unordered[k] < i);
        }
    }
    let p = particles[i];
    sorted[j] = p;
    values[j] = i;
    if in_grid(p) && depth_averaged() {
        let k = depth_index(depth_cell(p.pos_radius.xz));
        if k >= 0 {
            atomicAdd(&depth[k], depth_counts(p));
        }
    }
}
