// Samples the field of Eq. 16 at the voxel corners of the listed bricks (bricks.wgsl), one
// workgroup a brick, from the simulation's sorted grid: gathered where a particle is near,
// cleared where one was only last frame. Elsewhere it stays zero, exactly what the gather would
// give. Twin of `GridView::field` in field.rs (which gives exactly zero there too).

@group(0) @binding(4) var<storage, read> state: array<u32>;
@group(0) @binding(5) var<storage, read> particles: array<Particle>;
@group(0) @binding(6) var<storage, read_write> field: array<f32>;
@group(0) @binding(7) var<storage, read> bricks: array<u32>;
@group(0) @binding(12) var<storage, read> brick_list: array<u32>;
@group(0) @binding(15) var<storage, read> brick_args: array<u32>;

fn field_at(x: vec3<f32>) -> f32 {
    let home = cell_coord(x);
    let h = sim.cell_size;
    var f = 0.0;
    let pieces = row_pieces(home);
    for (var dz = -1; dz <= 1; dz++) {
        for (var dy = -1; dy <= 1; dy++) {
            for (var piece = 0u; piece < pieces; piece++) {
                let range = row_piece(home, dy, dz, pieces, piece);
                for (var k = range.x; k < range.y; k++) {
                    let p = particles[k];
                    let g = length(x - p.pos_radius.xyz);
                    if g < h {
                        let q = g / h;
                        let w = (1.0 - q * q) * (1.0 - q * q);
                        f += mesher.mass_scale / p.vel_inv_mass.w * mesher.radius_ref / max(g, 0.1 * mesher.radius_ref) * w;
                    }
                }
            }
        }
    }
    return f;
}

@compute @workgroup_size(256)
fn sample_field(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let g = group_index(wg, num_wg);
    if g >= brick_args[BRICK_ARGS_LISTED] {
        return;
    }
    let b = brick_list[g];
    let flags = bricks[b];
    if flags == 0u {
        // Listed for its voxels only: its field is zero already.
        return;
    }
    let near = (flags & BRICK_NEAR) != 0u;
    let origin = vec3<f32>(bitcast<f32>(state[STATE_ORIGIN]), bitcast<f32>(state[STATE_ORIGIN + 1u]), bitcast<f32>(state[STATE_ORIGIN + 2u]));
    let corner = brick_coord(b) * MESHER_BRICK;
    for (var j = lid; j < BRICK_SAMPLES; j += WORKGROUP_SIZE) {
        let s = corner + brick_offset(j);
        if any(s >= sample_dims()) {
            continue;
        }
        var f = 0.0;
        if near {
            f = field_at(origin + vec3<f32>(s) * mesher.voxel_size);
        }
        field[sample_index(s)] = f;
    }
}
