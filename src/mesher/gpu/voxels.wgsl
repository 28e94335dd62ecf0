// Per voxel: classify (case, triangle count, occupancy), compact the occupied voxels after the
// scans, and finish: the totals, generate's indirect dispatch and the surface's indirect draw.

@group(0) @binding(2) var<storage, read> field: array<f32>;
@group(0) @binding(3) var<storage, read> table: array<u32>;
@group(0) @binding(4) var<storage, read_write> voxel_case: array<u32>;
// Triangle counts, scanned in place into each voxel's first triangle.
@group(0) @binding(5) var<storage, read_write> voxel_triangles: array<u32>;
// Occupancy flags, scanned in place into each occupied voxel's slot in `active_voxels`.
@group(0) @binding(6) var<storage, read_write> voxel_active: array<u32>;
@group(0) @binding(7) var<storage, read_write> active_voxels: array<u32>;
@group(0) @binding(8) var<storage, read_write> state: array<u32>;
// The brick occupancy (window.wgsl): outside marked bricks the field is zero.
@group(0) @binding(10) var<storage, read> bricks: array<u32>;

fn triangle_count(case_index: u32) -> u32 {
    return (table[case_index + 1u] - table[case_index]) / 3u;
}

// Whether a corner of the voxel at `base` lies in a marked brick: if none does, its field is
// zero at every corner and the voxel is empty without reading the field.
fn near_snow(base: vec3<u32>) -> bool {
    let first = base / MESHER_BRICK;
    let last = (base + vec3<u32>(1u)) / MESHER_BRICK;
    for (var z = first.z; z <= last.z; z++) {
        for (var y = first.y; y <= last.y; y++) {
            for (var x = first.x; x <= last.x; x++) {
                if bricks[brick_id(vec3<u32>(x, y, z))] != 0u {
                    return true;
                }
            }
        }
    }
    return false;
}

@compute @workgroup_size(256)
fn classify(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let v = thread_index(wg, num_wg, lid);
    if v >= num_voxels() {
        return;
    }
    let base = voxel_coord(v);
    var case_index = 0u;
    if near_snow(base) {
        for (var c = 0u; c < 8u; c++) {
            if field[sample_index(base + corner_offset(c))] > mesher.iso {
                case_index |= 1u << c;
            }
        }
    }
    let n = triangle_count(case_index);
    voxel_case[v] = case_index;
    voxel_triangles[v] = n;
    voxel_active[v] = select(0u, 1u, n > 0u);
}

@compute @workgroup_size(256)
fn compact(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let v = thread_index(wg, num_wg, lid);
    if v < num_voxels() && triangle_count(voxel_case[v]) > 0u {
        active_voxels[voxel_active[v]] = v;
    }
}

@compute @workgroup_size(1)
fn finish() {
    let last = num_voxels() - 1u;
    let n = triangle_count(voxel_case[last]);
    let triangles = voxel_triangles[last] + n;
    let occupied = voxel_active[last] + select(0u, 1u, n > 0u);
    let groups = (occupied + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let x = min(groups, 65535u);
    state[STATE_DISPATCH] = x;
    state[STATE_DISPATCH + 1u] = select(1u, (groups + x - 1u) / x, x > 0u);
    state[STATE_DISPATCH + 2u] = 1u;
    state[STATE_DRAW] = 3u * min(triangles, mesher.max_triangles);
    state[STATE_DRAW + 1u] = 1u;
    state[STATE_DRAW + 2u] = 0u;
    state[STATE_DRAW + 3u] = 0u;
    state[STATE_TRIANGLES] = triangles;
    state[STATE_ACTIVE] = occupied;
}
