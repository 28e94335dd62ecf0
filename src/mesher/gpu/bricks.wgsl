// The bricks this frame's per-brick passes work on, in brick order: those a particle is near
// (their field is splatted), those it was near last frame (their field is cleared) and those
// whose voxels have a corner in a brick it is near (their voxels are classified). Everywhere
// else the field is already zero and every voxel empty, so the mesher's cost follows the snow,
// not the window. Listing is a scan of one flag a brick (`brick_slots`, one more entry than
// bricks so the last holds the count).

@group(0) @binding(4) var<storage, read> bricks: array<u32>;
@group(0) @binding(11) var<storage, read_write> brick_slots: array<u32>;
@group(0) @binding(12) var<storage, read_write> brick_list: array<u32>;
// Per brick: its voxels' triangles and occupied voxels (classify writes them for listed bricks).
@group(0) @binding(13) var<storage, read_write> brick_triangles: array<u32>;
@group(0) @binding(14) var<storage, read_write> brick_active: array<u32>;
@group(0) @binding(15) var<storage, read_write> brick_args: array<u32>;

// Whether a voxel based in brick b has a corner in a brick a particle is near: corners reach
// one sample past the brick, into the next brick along each axis.
fn voxels_near_snow(b: u32) -> bool {
    let c = brick_coord(b);
    let d = brick_dims();
    for (var z = c.z; z <= min(c.z + 1u, d.z - 1u); z++) {
        for (var y = c.y; y <= min(c.y + 1u, d.y - 1u); y++) {
            for (var x = c.x; x <= min(c.x + 1u, d.x - 1u); x++) {
                if (bricks[brick_id(vec3<u32>(x, y, z))] & BRICK_NEAR) != 0u {
                    return true;
                }
            }
        }
    }
    return false;
}

// One thread a brick and one more for the count's entry: flags the listed bricks and zeroes every
// brick's totals (unlisted bricks have no triangles).
@compute @workgroup_size(256)
fn list_bricks(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let b = thread_index(wg, num_wg, lid);
    let n = num_bricks();
    if b > n {
        return;
    }
    var listed = false;
    if b < n {
        listed = (bricks[b] & BRICK_WAS_NEAR) != 0u || voxels_near_snow(b);
    }
    brick_slots[b] = select(0u, 1u, listed);
    brick_triangles[b] = 0u;
    brick_active[b] = 0u;
}

// After the scan: each listed brick at its slot, and the per-brick passes' dispatch.
@compute @workgroup_size(256)
fn place_bricks(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let b = thread_index(wg, num_wg, lid);
    let n = num_bricks();
    if b >= n {
        return;
    }
    if brick_slots[b + 1u] > brick_slots[b] {
        brick_list[brick_slots[b]] = b;
    }
    if b == 0u {
        let listed = brick_slots[n];
        let args = dispatch_args(listed);
        for (var k = 0u; k < 3u; k++) {
            brick_args[k] = args[k];
        }
        brick_args[BRICK_ARGS_LISTED] = listed;
    }
}
