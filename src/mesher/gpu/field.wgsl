// Samples the field of Eq. 16 at every voxel corner from the simulation's sorted grid; in bricks
// no particle is near (window.wgsl) the field is zero without a gather. Twin of `GridView::field`
// in field.rs (which gives exactly zero there too).

@group(0) @binding(4) var<storage, read> state: array<u32>;
@group(0) @binding(5) var<storage, read> particles: array<Particle>;
@group(0) @binding(6) var<storage, read_write> field: array<f32>;
@group(0) @binding(7) var<storage, read> bricks: array<u32>;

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
    let i = thread_index(wg, num_wg, lid);
    let d = sample_dims();
    if i >= d.x * d.y * d.z {
        return;
    }
    let su = vec3<u32>(i % d.x, i / d.x % d.y, i / (d.x * d.y));
    if bricks[brick_index(su)] == 0u {
        field[i] = 0.0;
        return;
    }
    let s = vec3<f32>(su);
    let origin = vec3<f32>(bitcast<f32>(state[STATE_ORIGIN]), bitcast<f32>(state[STATE_ORIGIN + 1u]), bitcast<f32>(state[STATE_ORIGIN + 2u]));
    field[i] = field_at(origin + s * mesher.voxel_size);
}
