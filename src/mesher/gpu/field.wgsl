// The field of Eq. 16 at the voxel corners, splatted: each live particle adds its term at the
// samples within the field's support (one grid cell) of it, in whole counts (FIELD_COUNTS a unit)
// with integer atomics, so the sum is the same whatever the order. Three passes: clear the listed
// bricks' samples (bricks.wgsl) a particle is near or was near last frame, splat, then turn the
// near bricks' counts into the field (f32, in place). Elsewhere the field stays zero, exactly
// what the sum would give. Twin of `GridView::field` in field.rs.

@group(0) @binding(4) var<storage, read> state: array<u32>;
@group(0) @binding(5) var<storage, read> particles: array<Particle>;
// Counts while splatting, the field (f32 bits) after `finish_field`.
@group(0) @binding(6) var<storage, read_write> field: array<atomic<u32>>;
@group(0) @binding(7) var<storage, read> bricks: array<u32>;

fn window_origin() -> vec3<f32> {
    return vec3<f32>(bitcast<f32>(state[STATE_ORIGIN]), bitcast<f32>(state[STATE_ORIGIN + 1u]), bitcast<f32>(state[STATE_ORIGIN + 2u]));
}

// This workgroup's listed brick and its occupancy flags (zero flags: none).
fn listed_flags(wg: vec3<u32>, num_wg: vec3<u32>) -> vec2<u32> {
    let brick = listed_brick(wg, num_wg);
    return vec2<u32>(brick.x, select(0u, bricks[brick.x], brick.y != 0u));
}

@compute @workgroup_size(256)
fn clear_field(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let brick = listed_flags(wg, num_wg);
    if brick.y == 0u {
        // Not listed, or listed for its voxels only: its field is zero already.
        return;
    }
    let corner = brick_coord(brick.x) * MESHER_BRICK;
    for (var j = lid; j < BRICK_SAMPLES; j += WORKGROUP_SIZE) {
        let s = corner + brick_offset(j);
        if all(s < sample_dims()) {
            atomicStore(&field[sample_index(s)], 0u);
        }
    }
}

@compute @workgroup_size(256)
fn splat_field(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i >= sim.num_particles || !in_grid(particles[i]) {
        return;
    }
    let p = particles[i];
    let origin = window_origin();
    let h = sim.cell_size;
    let support = support_box((p.pos_radius.xyz - origin) / mesher.voxel_size, h);
    if support.empty {
        return;
    }
    for (var z = support.lo.z; z <= support.hi.z; z++) {
        for (var y = support.lo.y; y <= support.hi.y; y++) {
            for (var x = support.lo.x; x <= support.hi.x; x++) {
                let s = vec3<u32>(x, y, z);
                let g = length(origin + vec3<f32>(s) * mesher.voxel_size - p.pos_radius.xyz);
                if g < h {
                    atomicAdd(&field[sample_index(s)], field_counts(field_term(g, p.vel_inv_mass.w, h)));
                }
            }
        }
    }
}

@compute @workgroup_size(256)
fn finish_field(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let brick = listed_flags(wg, num_wg);
    if (brick.y & BRICK_NEAR) == 0u {
        return;
    }
    let corner = brick_coord(brick.x) * MESHER_BRICK;
    for (var j = lid; j < BRICK_SAMPLES; j += WORKGROUP_SIZE) {
        let s = corner + brick_offset(j);
        if all(s < sample_dims()) {
            let i = sample_index(s);
            atomicStore(&field[i], bitcast<u32>(f32(atomicLoad(&field[i])) / FIELD_COUNTS));
        }
    }
}
