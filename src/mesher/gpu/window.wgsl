// The sample window: the live particles' bounding box (atomics on order-preserving integer
// images of the coordinates), then the window centred on it and snapped to whole voxels
// (twin of `window_origin` in cpu.rs); then the bricks of samples some particle is near, so the
// field is made only there and its cost follows the snow, not the window (bricks.wgsl lists
// them).

@group(0) @binding(2) var<storage, read_write> state: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read> particles: array<Particle>;
// Per brick (surface.wgsl): BRICK_NEAR when a particle lies within the field's support (one grid
// cell) of one of its samples this frame, BRICK_WAS_NEAR when one did last frame.
@group(0) @binding(4) var<storage, read_write> bricks: array<atomic<u32>>;

fn ordered(f: f32) -> u32 {
    let b = bitcast<u32>(f);
    if (b & 0x80000000u) != 0u {
        return ~b;
    }
    return b | 0x80000000u;
}

fn unordered(u: u32) -> f32 {
    if (u & 0x80000000u) != 0u {
        return bitcast<f32>(u & 0x7fffffffu);
    }
    return bitcast<f32>(~u);
}

@compute @workgroup_size(1)
fn reset_bounds() {
    for (var k = 0u; k < 3u; k++) {
        atomicStore(&state[STATE_BOUNDS + k], 0xffffffffu);
        atomicStore(&state[STATE_BOUNDS + 3u + k], 0u);
    }
}

@compute @workgroup_size(256)
fn accumulate_bounds(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i >= sim.num_particles || !in_grid(particles[i]) {
        return;
    }
    let p = particles[i].pos_radius;
    for (var k = 0u; k < 3u; k++) {
        atomicMin(&state[STATE_BOUNDS + k], ordered(p[k]));
        atomicMax(&state[STATE_BOUNDS + 3u + k], ordered(p[k]));
    }
}

@compute @workgroup_size(1)
fn place_window() {
    var origin = mesher.fixed_origin;
    let lo = vec3<f32>(
        unordered(atomicLoad(&state[STATE_BOUNDS])),
        unordered(atomicLoad(&state[STATE_BOUNDS + 1u])),
        unordered(atomicLoad(&state[STATE_BOUNDS + 2u])),
    );
    let hi = vec3<f32>(
        unordered(atomicLoad(&state[STATE_BOUNDS + 3u])),
        unordered(atomicLoad(&state[STATE_BOUNDS + 4u])),
        unordered(atomicLoad(&state[STATE_BOUNDS + 5u])),
    );
    if mesher.follow != 0u && lo.x <= hi.x {
        let extent = vec3<f32>(mesher.dims) * mesher.voxel_size;
        let corner = 0.5 * (lo + hi) - 0.5 * extent;
        origin = floor(corner / mesher.voxel_size) * mesher.voxel_size;
    }
    for (var k = 0u; k < 3u; k++) {
        atomicStore(&state[STATE_ORIGIN + k], bitcast<u32>(origin[k]));
    }
}

// Last frame's marks become BRICK_WAS_NEAR, before this frame's are made.
@compute @workgroup_size(256)
fn age_bricks(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let b = thread_index(wg, num_wg, lid);
    if b < num_bricks() {
        let near = (atomicLoad(&bricks[b]) & BRICK_NEAR) != 0u;
        atomicStore(&bricks[b], select(0u, BRICK_WAS_NEAR, near));
    }
}

// Marks the bricks of every sample within one grid cell of a live particle (per axis, so a few
// more than the sphere needs): the samples its field term is splatted to (field.wgsl).
@compute @workgroup_size(256)
fn mark_bricks(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i >= sim.num_particles || !in_grid(particles[i]) {
        return;
    }
    let origin = vec3<f32>(
        bitcast<f32>(atomicLoad(&state[STATE_ORIGIN])),
        bitcast<f32>(atomicLoad(&state[STATE_ORIGIN + 1u])),
        bitcast<f32>(atomicLoad(&state[STATE_ORIGIN + 2u])),
    );
    let support = support_box((particles[i].pos_radius.xyz - origin) / mesher.voxel_size, sim.cell_size);
    if support.empty {
        return;
    }
    let first = support.lo / MESHER_BRICK;
    let last = support.hi / MESHER_BRICK;
    for (var z = first.z; z <= last.z; z++) {
        for (var y = first.y; y <= last.y; y++) {
            for (var x = first.x; x <= last.x; x++) {
                atomicOr(&bricks[brick_id(vec3<u32>(x, y, z))], BRICK_NEAR);
            }
        }
    }
}
