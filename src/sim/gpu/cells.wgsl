// Cell ranges and reorder: after the sort, cell_start[c]..cell_end[c] are the sorted slots of every
// occupied cell c, and sorted[j] is the particle whose pair sorted to j. Each particle's volume is
// added to the flow depth field of its terrain cell. Entries of empty cells
// are left stale rather than cleared (an O(cells) pass): readers accept a range only when
// keys[cell_start[c]] == c, which no stale entry satisfies.

@group(0) @binding(1) var<storage, read> keys: array<u32>;
@group(0) @binding(2) var<storage, read> values: array<u32>;
@group(0) @binding(3) var<storage, read> particles: array<Particle>;
@group(0) @binding(4) var<storage, read_write> sorted: array<Particle>;
@group(0) @binding(5) var<storage, read_write> cell_start: array<u32>;
@group(0) @binding(6) var<storage, read_write> cell_end: array<u32>;
// The flow depth field, cleared around every particle by the hash pass.
@group(0) @binding(7) var<storage, read_write> depth: array<atomic<u32>>;

@compute @workgroup_size(256)
fn find_cells(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let j = thread_index(wg, num_wg, lid);
    let n = sim.num_particles;
    if j >= n {
        return;
    }
    let p = particles[values[j]];
    sorted[j] = p;
    if in_grid(p) && depth_averaged() {
        let k = depth_index(depth_cell(p.pos_radius.xz));
        if k >= 0 {
            atomicAdd(&depth[k], depth_counts(p));
        }
    }
    let c = keys[j];
    if c >= sim.num_cells {
        return;
    }
    if j == 0u || keys[j - 1u] != c {
        cell_start[c] = j;
    }
    if j + 1u == n || keys[j + 1u] != c {
        cell_end[c] = j + 1u;
    }
}
