// Per listed brick (bricks.wgsl), one workgroup each: classify its voxels (case, and each voxel's
// triangles and occupancy counted from the brick's start by a workgroup scan), then, after the
// scans of the bricks' totals, compact the occupied voxels; and finish: the totals, generate's
// indirect dispatch and the surface's indirect draw. The output is in brick order, then voxel
// order within a brick (the CPU reference's, `mesh` in cpu.rs).

@group(0) @binding(2) var<storage, read> field: array<f32>;
@group(0) @binding(3) var<storage, read> table: array<u32>;
@group(0) @binding(4) var<storage, read_write> voxel_case: array<u32>;
// Triangles before the voxel's in its brick; compact adds the brick's first triangle.
@group(0) @binding(5) var<storage, read_write> voxel_triangles: array<u32>;
// Occupied voxels before it in its brick.
@group(0) @binding(6) var<storage, read_write> voxel_active: array<u32>;
@group(0) @binding(7) var<storage, read_write> active_voxels: array<u32>;
@group(0) @binding(8) var<storage, read_write> state: array<u32>;
// The brick occupancy (window.wgsl): outside bricks a particle is near the field is zero.
@group(0) @binding(10) var<storage, read> bricks: array<u32>;
// Per brick: its triangles and occupied voxels, scanned into its first of each (one more entry
// than bricks: the totals).
@group(0) @binding(13) var<storage, read_write> brick_triangles: array<u32>;
@group(0) @binding(14) var<storage, read_write> brick_active: array<u32>;

// Each thread's voxels' triangles (high 16 bits) and occupancy (low), scanned across the
// workgroup. A brick of 512 voxels has at most 4,096 triangles, so neither half overflows.
var<workgroup> partial: array<u32, WORKGROUP_SIZE>;

fn triangle_count(case_index: u32) -> u32 {
    return (table[case_index + 1u] - table[case_index]) / 3u;
}

// Whether a corner of the voxel at `base` lies in a brick a particle is near: if none does, its
// field is zero at every corner and the voxel is empty without reading the field.
fn near_snow(base: vec3<u32>) -> bool {
    let first = base / MESHER_BRICK;
    let last = (base + vec3<u32>(1u)) / MESHER_BRICK;
    for (var z = first.z; z <= last.z; z++) {
        for (var y = first.y; y <= last.y; y++) {
            for (var x = first.x; x <= last.x; x++) {
                if (bricks[brick_id(vec3<u32>(x, y, z))] & BRICK_NEAR) != 0u {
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
    let brick = listed_brick(wg, num_wg);
    let b = brick.x;
    let corner = brick_coord(b) * MESHER_BRICK;
    var cases: array<u32, BRICK_SHARE>;
    var counts: array<u32, BRICK_SHARE>;
    var own = 0u;
    for (var k = 0u; k < BRICK_SHARE; k++) {
        let base = corner + brick_offset(lid * BRICK_SHARE + k);
        var case_index = 0u;
        if brick.y != 0u && all(base < mesher.dims) && near_snow(base) {
            for (var c = 0u; c < 8u; c++) {
                if field[sample_index(base + corner_offset(c))] > mesher.iso {
                    case_index |= 1u << c;
                }
            }
        }
        let n = triangle_count(case_index);
        cases[k] = case_index;
        counts[k] = (n << 16u) | select(0u, 1u, n > 0u);
        own += counts[k];
    }
    // Inclusive scan of the threads' counts (Hillis–Steele).
    partial[lid] = own;
    workgroupBarrier();
    for (var offset = 1u; offset < WORKGROUP_SIZE; offset <<= 1u) {
        var add = 0u;
        if lid >= offset {
            add = partial[lid - offset];
        }
        workgroupBarrier();
        partial[lid] += add;
        workgroupBarrier();
    }
    if brick.y == 0u {
        return;
    }
    var before = partial[lid] - own;
    for (var k = 0u; k < BRICK_SHARE; k++) {
        let base = corner + brick_offset(lid * BRICK_SHARE + k);
        if all(base < mesher.dims) {
            let v = voxel_id(base);
            voxel_case[v] = cases[k];
            voxel_triangles[v] = before >> 16u;
            voxel_active[v] = before & 0xffffu;
        }
        before += counts[k];
    }
    if lid == WORKGROUP_SIZE - 1u {
        brick_triangles[b] = partial[lid] >> 16u;
        brick_active[b] = partial[lid] & 0xffffu;
    }
}

@compute @workgroup_size(256)
fn compact(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let brick = listed_brick(wg, num_wg);
    if brick.y == 0u {
        return;
    }
    let b = brick.x;
    let corner = brick_coord(b) * MESHER_BRICK;
    for (var j = lid; j < BRICK_SAMPLES; j += WORKGROUP_SIZE) {
        let base = corner + brick_offset(j);
        if all(base < mesher.dims) {
            let v = voxel_id(base);
            if triangle_count(voxel_case[v]) > 0u {
                active_voxels[brick_active[b] + voxel_active[v]] = v;
                voxel_triangles[v] += brick_triangles[b];
            }
        }
    }
}

@compute @workgroup_size(1)
fn finish() {
    let n = num_bricks();
    let triangles = brick_triangles[n];
    let occupied = brick_active[n];
    let args = dispatch_args((occupied + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE);
    for (var k = 0u; k < 3u; k++) {
        state[STATE_DISPATCH + k] = args[k];
    }
    state[STATE_DRAW] = 3u * min(triangles, mesher.max_triangles);
    state[STATE_DRAW + 1u] = 1u;
    state[STATE_DRAW + 2u] = 0u;
    state[STATE_DRAW + 3u] = 0u;
    state[STATE_TRIANGLES] = triangles;
    state[STATE_ACTIVE] = occupied;
}
