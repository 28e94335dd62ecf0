// The sample window: the live particles' bounding box (atomics on order-preserving integer
// images of the coordinates), then the window centred on it and snapped to whole voxels.
// Twin of `window_origin` in cpu.rs.

@group(0) @binding(2) var<storage, read_write> state: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read> particles: array<Particle>;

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
