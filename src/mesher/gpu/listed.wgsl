// The bricks listed for this frame (bricks.wgsl), as the per-brick passes read them: one
// workgroup a listed brick.

@group(0) @binding(12) var<storage, read> brick_list: array<u32>;
@group(0) @binding(15) var<storage, read> brick_args: array<u32>;

// This workgroup's brick and 1 if it is listed, else (0, 0): dispatches round up to whole rows
// of groups.
fn listed_brick(wg: vec3<u32>, num_wg: vec3<u32>) -> vec2<u32> {
    let g = group_index(wg, num_wg);
    let listed = g < brick_args[BRICK_ARGS_LISTED];
    return vec2<u32>(select(0u, brick_list[min(g, num_bricks() - 1u)], listed), select(0u, 1u, listed));
}
